"""The package's public calls keep working whatever was imported before them."""


def test_adapt_and_correct_stay_callable_after_their_packages_are_imported(monkeypatch):
    # load_config imports mjxrestore.adapt.config, which binds the package `mjxrestore.adapt`
    # over the top-level function of that name: README's `mjxrestore.adapt(clip, config=cfg)`
    # then met a module.
    from mjxrestore.config import load_config

    load_config()
    import mjxrestore.adapt
    import mjxrestore.correct

    calls = []
    monkeypatch.setattr(mjxrestore.adapt, "adapt", lambda *a, **k: calls.append(("adapt", a, k)))
    monkeypatch.setattr(mjxrestore.correct, "correct",
                        lambda *a, **k: calls.append(("correct", a, k)))
    mjxrestore.adapt("clip", config="cfg")
    mjxrestore.correct("clip", masks="m")
    assert calls == [("adapt", ("clip",), {"config": "cfg"}),
                     ("correct", ("clip",), {"masks": "m"})]
    # The packages are still packages.
    assert callable(mjxrestore.adapt.adapt_many) and hasattr(mjxrestore.correct, "detect")
