"""The package's public calls are plain functions, whatever was imported before them."""

import inspect


def test_adapt_and_correct_are_plain_functions_beside_their_packages(monkeypatch):
    # load_config imports mjxrestore.adaptation.config and mjxrestore.correction.config; the
    # packages (PTM, MCM) bind their own names on `mjxrestore`, never `adapt` or `correct`.
    from mjxrestore.config import load_config

    load_config()
    import mjxrestore
    import mjxrestore.adaptation
    import mjxrestore.correction

    for name in ("adapt", "adapt_many", "correct", "restore", "pretrain", "load_clip"):
        assert inspect.isfunction(getattr(mjxrestore, name)), name
    assert inspect.ismodule(mjxrestore.adaptation) and inspect.ismodule(mjxrestore.correction)
    assert inspect.isfunction(mjxrestore.adaptation.adapt)
    assert inspect.isfunction(mjxrestore.adaptation.adapt_many)
    assert inspect.isfunction(mjxrestore.correction.correct)
    assert type(mjxrestore.adaptation) is type(inspect) is type(mjxrestore.correction)

    # The top-level functions call the packages' ones.
    calls = []
    monkeypatch.setattr(mjxrestore.adaptation, "adapt",
                        lambda *a, **k: calls.append(("adapt", a, k)))
    monkeypatch.setattr(mjxrestore.correction, "correct",
                        lambda *a, **k: calls.append(("correct", a, k)))
    mjxrestore.adapt("clip", config="cfg")
    mjxrestore.correct("clip", masks="m")
    assert calls == [("adapt", ("clip",), {"policy": None, "config": "cfg"}),
                     ("correct", ("clip",), {"masks": "m", "keypoints": None, "camera": None})]


def test_every_public_name_is_there():
    import mjxrestore

    for name in mjxrestore.__all__:
        assert hasattr(mjxrestore, name), name
    assert {"Clip", "ClipError", "adapt", "adapt_many", "correct", "detect_format", "load_clip",
            "pretrain", "restore"} <= set(mjxrestore.__all__)
