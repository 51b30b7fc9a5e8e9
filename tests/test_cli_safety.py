"""Never lose a user's file or a run's work (issue 38): every case a new user tries with bad
outputs, bad folders and interruptions ends in one line and an exit code a script can rely on,
before anything compiles, with the files there byte-for-byte as they were.

The cases run the command line in-process (`mjxrestore.cli.main`); each one fails before any
loading, tracing or compiling of the expensive kind, so the table costs seconds. The stops are
tested with a stand-in for the adaptation loop (`adapt_many`), which calls the real
`stopping.check` between its clips: the files, the message and the resume are the real ones."""

import hashlib
import json
import os
import pathlib
import shutil
import signal
import tempfile
import types

import numpy as np
import pytest

from mjxrestore import outputs, stopping
from mjxrestore.cli import main


def snapshot(root: pathlib.Path) -> dict:
    """Every file under `root` -> the sha256 of its bytes (folders as 'dir')."""
    out = {}
    for p in sorted(root.rglob("*")):
        rel = str(p.relative_to(root))
        out[rel] = "dir" if p.is_dir() else hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def _unwritable_folder(tmp: pathlib.Path) -> str | None:
    """A folder this process cannot write in: a read-only one, or, as root (who writes there
    anyway), /sys; None when there is none."""
    if os.geteuid() != 0:
        d = tmp / "readonly"
        d.mkdir()
        d.chmod(0o555)
        return str(d)
    try:
        fd, p = tempfile.mkstemp(dir="/sys")
    except OSError:
        return "/sys"
    os.close(fd)
    os.unlink(p)
    return None


@pytest.fixture
def work(tmp_path, motions_dir, monkeypatch):
    """A folder a new user works in: a DeepMimic clip, a CMU BVH, an earlier output file, an
    output folder that holds a run, a file, and folders of motion files that fail to load."""
    monkeypatch.chdir(tmp_path)
    shutil.copy(motions_dir / "deepmimic" / "humanoid3d_walk.txt", "walk.txt")
    shutil.copy(motions_dir / "cmu" / "01_01.bvh", "a.bvh")
    assert main(["convert", "walk.txt", "old.npz"]) == 0
    pathlib.Path("old.gif").write_bytes(b"GIF89a not really")
    pathlib.Path("old.png").write_bytes(b"\x89PNG not really")
    pathlib.Path("old.window0.msgpack").write_bytes(b"an earlier window's policy")
    pathlib.Path("afile").write_text("a file, not a folder")
    pathlib.Path("done").mkdir()
    (pathlib.Path("done") / "summary.json").write_text('{"success": true}')
    text = pathlib.Path("walk.txt").read_text()
    bad = pathlib.Path("bad")
    bad.mkdir()
    (bad / "LICENSE.txt").write_text("zlib licence: not a motion")  # prose: left out
    (bad / "truncated.txt").write_text(text[: len(text) // 2])       # DeepMimic cut short
    good = pathlib.Path("good")
    good.mkdir()
    shutil.copy("walk.txt", good / "walk.txt")
    (good / "empty.npz").write_bytes(b"")
    (good / "text.npz").write_text("not a zip")
    pathlib.Path("run").mkdir()
    (pathlib.Path("run") / "metrics.jsonl").write_text('{"iteration": 1}\n')
    (pathlib.Path("run") / "config.yaml").write_text("seed: 0\n")
    pathlib.Path("ib").mkdir()
    (pathlib.Path("ib") / "checkpoints").mkdir()
    return tmp_path


CPU = ["-c", "cpu", "adapt.num_envs=2", "adapt.max_iters=0"]

# (argv, exit code, substring of the one-line message). Nothing may change on disk.
CASES = [
    # The case 1: over an input, unknown extensions.
    (["convert", "walk.txt", "walk.txt"], 2, "walk.txt: is an input of this command"),
    (["convert", "a.bvh", "a.bvh"], 2, "a.bvh: is an input of this command"),
    (["convert", "a.bvh", "./a.bvh", "--force"], 2, "is an input"),  # --force never allows it
    (["convert", "a.bvh", "x.fbx"], 2, "x.fbx: unknown motion file extension '.fbx'; supported: "
     ".amass.npz, .npz, .bvh"),
    (["convert", "a.bvh", "x.txt"], 2, "unknown motion file extension '.txt'"),
    (["convert", "a.bvh", "x"], 2, "unknown motion file extension 'none'"),
    (["convert", "walk.txt", "old.npz"], 2, "old.npz: exists; pass --force to replace it"),
    # Case 2: outputs that are folders, files, or cannot be written.
    (["convert", "walk.txt", "done"], 2, "done: is a folder"),
    (["convert", "walk.txt", "afile/x.npz"], 2, "afile: exists and is not a folder"),
    (["restore", "walk.txt", "--out", "afile", *CPU], 2, "afile: exists and is not a folder"),
    (["restore", "walk.txt", "--out", "afile/sub", *CPU], 2, "afile: exists and is not a folder"),
    (["restore", "walk.txt", "--out", "done", *CPU], 2,
     "done: not empty (1 entry: summary.json); pass --force"),
    (["restore", "done/summary.json", "--out", "done", "--force", *CPU], 2,
     "done/summary.json: is an input of this command and would be written over in done"),
    (["restore", "walk.txt", "--out", "run", "--force", "-c", "run/config.yaml"], 2,
     "run/config.yaml: is an input of this command and would be written over in run"),
    (["correct", "walk.txt", "--out", "afile", "--keypoints", "k.json"], 2,
     "afile: exists and is not a folder"),
    (["adapt", "walk.txt", "--out", "walk.txt", *CPU], 2, "walk.txt: is an input"),
    (["adapt", "walk.txt", "--out", "x.fbx", *CPU], 2, "unknown motion file extension '.fbx'"),
    (["adapt", "walk.txt", "--out", "old.npz", *CPU], 2, "old.npz: exists; pass --force"),
    (["adapt", "walk.txt", "--out", "new.npz", "--save-policy", "p.txt", *CPU], 2,
     "p.txt: unknown policy extension '.txt'; supported: .msgpack"),
    (["adapt", "walk.txt", "--out", "new.npz", "--save-policy", "old.msgpack", *CPU], 2,
     "old.window0.msgpack: exists (a window's policy of an earlier run); pass --force"),
    (["render", "walk.txt", "--out", "old.gif"], 2, "old.gif: exists; pass --force"),
    (["render", "walk.txt", "--out", "x.avi"], 2, "output must end in .mp4 or .gif"),
    (["plot", "feet", "walk.txt", "--out", "old.png"], 2, "old.png: exists; pass --force"),
    (["plot", "feet", "walk.txt", "--out", "x.jpg"], 2, "unknown plot extension '.jpg'"),
    (["benchmark", "--clips", "walk.txt", "--out", "done"], 2, "done: not empty"),
    (["benchmark", "--clips", "walk.txt", "--out", "afile"], 2, "exists and is not a folder"),
    (["eval-policy", "p.msgpack", "--json", "old.npz"], 2, "unknown results file extension"),
    # restore-many: its folder, and (case 3) motion files that fail to load.
    (["restore-many", "good", "--out", "afile", *CPU], 2, "afile: exists and is not a folder"),
    (["restore-many", "good", "--out", "done", *CPU], 2, "or --skip-existing to go on"),
    (["restore-many", "bad", "--out", "new", *CPU], 2, "truncated.txt: not a DeepMimic motion"),
    (["restore-many", "good", "--out", "new", *CPU], 2, "empty.npz"),
    (["restore-many", "bad", "--out", "new", "--keep-going", *CPU], 2,
     "no input loaded"),
    (["restore-many", "good", "--out", "good/restored", *CPU], 2,
     "good/restored: inside the input folder good"),
    (["restore-many", "good", "--out", "good", "--skip-existing", *CPU], 2,
     "good: is an input of this command"),
    # Case 5: a trainer's folder that holds a run.
    (["pretrain", "train.run_dir=run"], 2, "run: holds a run (metrics.jsonl, config.yaml); pass "
     "train.resume=true to go on with it, --force to replace it"),
    (["train-inbetween", "out_dir=ib"], 2, "ib: holds a run (checkpoints); pass resume=true"),
    # The input side holds as before.
    (["info", "nope.bvh"], 2, "nope.bvh: no such file"),
    (["restore", "nope.txt", "--out", "new", *CPU], 2, "nope.txt: no such file"),
]


@pytest.mark.parametrize("argv,code,message", CASES, ids=[" ".join(c[0][:4]) for c in CASES])
def test_refused_before_any_work_with_one_line_and_nothing_written(work, capsys, argv, code,
                                                                   message):
    before = snapshot(work)
    assert main(argv) == code
    err = capsys.readouterr().err
    assert message in err, err
    lines = err.strip().splitlines()
    assert lines[-1].startswith(f"mjxrestore {argv[0]}: error: "), err
    assert "Traceback" not in err
    assert snapshot(work) == before  # no file changed, none added (no empty folder left)


def test_an_unwritable_output_is_refused_before_any_work(work, capsys, monkeypatch):
    folder = _unwritable_folder(work)
    if folder is None:  # root where /sys takes files: a read-only folder whose probe write fails
        folder = str(work / "readonly")
        os.mkdir(folder)
        real = tempfile.mkstemp

        def refuse(*args, dir=None, **kw):
            if dir is not None and str(dir).startswith(folder):
                raise PermissionError(13, "Permission denied")
            return real(*args, dir=dir, **kw)

        monkeypatch.setattr("mjxrestore.outputs.tempfile.mkstemp", refuse)
    before = snapshot(work)
    for argv in (["convert", "walk.txt", f"{folder}/x.npz"],
                 ["restore", "walk.txt", "--out", f"{folder}/new", *CPU]):
        assert main(argv) == 2
        err = capsys.readouterr().err
        assert folder in err and "Traceback" not in err and len(err.strip().splitlines()) == 1
    assert snapshot(work) == before


def test_force_writes_over_an_earlier_output_only(work, capsys):
    old = pathlib.Path("old.npz").read_bytes()
    assert main(["convert", "a.bvh", "old.npz", "--force"]) == 0
    assert pathlib.Path("old.npz").read_bytes() != old  # the BVH's motion now
    assert main(["convert", "walk.txt", "walk.bvh"]) == 0
    assert sorted(p.name for p in work.iterdir() if p.name.startswith(".")) == []  # no temp


def test_left_out_files_and_keep_going(work, capsys, monkeypatch):
    """Only files that do not claim to be motion are left out; --keep-going lists the ones that
    fail to load as failed (in the printed summary and summary.json) and goes on."""
    from mjxrestore import pipeline

    got = {}

    def fake_restore_many(inputs, **kw):  # what the command hands over, without adapting
        got.update(kw, inputs=inputs)
        files = pipeline.motion_files(inputs)
        got["files"] = [f.name for f in files]
        kw["failed"].append({"input": "good/empty.npz", "error": "good/empty.npz: not valid"})
        return []

    monkeypatch.setattr(pipeline, "restore_many", fake_restore_many)
    assert main(["restore-many", "good", "bad", "--out", "new", "--keep-going", *CPU]) == 0
    printed = capsys.readouterr()
    out = printed.out
    assert "bad: not motion files, left out: LICENSE.txt" in printed.err  # logged
    assert got["keep_going"] and got["files"] == ["empty.npz", "text.npz", "walk.txt",
                                                  "truncated.txt"]
    assert "failed (left out, --keep-going): good/empty.npz: not valid" in out


def test_version(capsys):
    from mjxrestore import __version__

    with pytest.raises(SystemExit) as e:
        main(["--version"])
    assert e.value.code == 0 and capsys.readouterr().out.strip() == f"mjxrestore {__version__}"


def test_outputs_policy_helpers(tmp_path):
    assert outputs.kind_of("A.AMASS.NPZ", outputs.CLIP_KINDS) == "amass"
    assert outputs.kind_of("a.npz", outputs.CLIP_KINDS) == "clip"
    with pytest.raises(outputs.OutputError, match="supported: .mp4, .gif"):
        outputs.kind_of("a.webm", outputs.VIDEO_KINDS, "video")
    from mjxrestore.motion.clip import Clip

    clip = Clip(30.0, np.zeros((3, 3)), np.broadcast_to([1.0, 0, 0, 0], (3, 24, 4)))
    with pytest.raises(ValueError, match="unknown motion file extension '.fbx'"):
        clip.save(tmp_path / "x.fbx")  # the library too: no npz bytes under another name
    assert not (tmp_path / "x.fbx").exists()
    # A failed command removes the folders its checks made, and only those.
    outputs.forget_created()
    outputs.check_folder(tmp_path / "a" / "b")
    (tmp_path / "keep").mkdir()
    outputs.check_folder(tmp_path / "keep")
    outputs.remove_created()
    assert not (tmp_path / "a").exists() and (tmp_path / "keep").is_dir()


# --- stops -----------------------------------------------------------------------------------


def test_stop_on_signal_sets_the_flag_then_a_second_ctrl_c_aborts(capsys):
    before = {s: signal.getsignal(s) for s in stopping.GracefulStop.SIGNALS}
    with stopping.StopOnSignal("restore-many"):
        stopping.check("nothing yet")  # no signal: no stop
        os.kill(os.getpid(), signal.SIGTERM)
        assert stopping.requested() == signal.SIGTERM
        with pytest.raises(stopping.Stopped) as e:
            stopping.check("kept 1 of 3")
        assert e.value.exit_code == 143 and str(e.value) == "kept 1 of 3"
        with pytest.raises(KeyboardInterrupt):
            os.kill(os.getpid(), signal.SIGINT)
    assert "SIGTERM: stopping restore-many" in capsys.readouterr().err
    assert {s: signal.getsignal(s) for s in stopping.GracefulStop.SIGNALS} == before
    assert stopping.requested() is None


def _fake_adapt_many(stop_after: int | None, signum=signal.SIGINT, seen=None):
    """A stand-in for `adapt_many`: each clip 'adapted' at once (its input as the result), the
    real `stopping.check` between clips, and after `stop_after` clips the signal sent to this
    process, as a user's Ctrl-C would come."""

    def adapt_many(clips, policy=None, config=None, progress=True, slots=None, where="",
                   on_result=None, **program):
        results = []
        for j, clip in enumerate(clips):
            stopping.check(f"{where}: stopped at adaptation iteration {j}, {j} of {len(clips)} "
                           f"clips finished")
            res = types.SimpleNamespace(
                clip=clip, success=True, iterations=0, best_iteration=0, tracked_fraction=1.0,
                windows=None, wall_time_s=0.1, batch_wall_time_s=0.1, compile_time_s=0.0,
                residual_force_n=(0.0, 0.0))
            if seen is not None:
                seen.append((clip.name, program))
            if on_result is not None:
                on_result(j, res)
            results.append(res)
            if stop_after is not None and j + 1 == stop_after:
                os.kill(os.getpid(), signum)
        return results

    return adapt_many


def test_interrupted_restore_many_keeps_finished_clips_and_resumes(work, capsys, monkeypatch):
    """Ctrl-C after the first of three clips: that clip's files are whole on disk, one line
    says what was kept and how to go on, exit 130; the resume with --skip-existing adapts only
    the other two and writes the summary over all three. SIGTERM exits 143."""
    import mjxrestore.adaptation as A

    data = pathlib.Path("three")
    data.mkdir()
    for name in ("a", "b", "c"):
        shutil.copy("walk.txt", data / f"{name}.txt")
    argv = ["restore-many", "three", "--out", "out", "--one-program", "--slots", "3", *CPU]
    monkeypatch.setattr(A, "adapt_many", _fake_adapt_many(stop_after=1))
    assert main(argv) == 130
    err = capsys.readouterr().err
    # restore-many's progress lines (logged), the notice at the signal, then the last line
    notice, line = err.strip().splitlines()[-2:]
    assert notice.startswith("SIGINT: stopping restore-many at the next adaptation iteration")
    assert line.startswith("mjxrestore restore-many: stopped by SIGINT: restore-many: stopped")
    assert "kept 1 of 3 clips in out" in line and "--skip-existing" in line
    assert sorted(p.name for p in pathlib.Path("out").iterdir()) == ["a"]
    assert sorted(p.name for p in pathlib.Path("out/a").iterdir()) == [
        "config.yaml", "restored.bvh", "restored.npz", "summary.json"]
    kept = snapshot(work / "out")

    assert main(argv) == 2  # not again into the same folder without a flag
    assert "--skip-existing" in capsys.readouterr().err

    seen = []
    monkeypatch.setattr(A, "adapt_many", _fake_adapt_many(stop_after=None, seen=seen))
    assert main(argv + ["--skip-existing"]) == 0
    assert "1 restored before (skipped)" in capsys.readouterr().err
    # b and c only, in the program of the stopped run (3 slots, padded as before: the
    # compilation cache serves it)
    assert len(seen) == 2 and all(p == {"pad_to": 64, "min_slots": 3} for _, p in seen), seen
    total = json.loads(pathlib.Path("out/summary.json").read_text())
    assert [r["name"] for r in total["clips"]] == ["a", "b", "c"] and total["failed"] == []
    after = snapshot(work / "out")
    assert all(after[k] == v for k, v in kept.items())  # a's files untouched by the resume

    monkeypatch.setattr(A, "adapt_many", _fake_adapt_many(stop_after=1, signum=signal.SIGTERM))
    assert main(argv[:3] + ["out2"] + argv[4:]) == 143
    assert "stopped by SIGTERM" in capsys.readouterr().err


def test_interrupted_restore_says_nothing_was_written(work, capsys, monkeypatch):
    """restore of one clip stopped mid-adaptation: no half result, a line saying so, 130; the
    restore summary of a whole run records version, policy, config.yaml and units."""
    import mjxrestore.adaptation as A

    def stopped(*a, **kw):
        os.kill(os.getpid(), signal.SIGINT)
        stopping.check("adapt: stopped at adaptation iteration 3")

    monkeypatch.setattr(A, "adapt", stopped)
    assert main(["restore", "walk.txt", "--out", "r", *CPU]) == 130
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert "nothing written to r" in line and "run the same command again" in line
    assert not pathlib.Path("r").exists()  # the folder the check made is gone again


def test_pretrain_stopped_before_its_end_exits_143(work, capsys, monkeypatch):
    """A trainer that notes an early stop (`stopping.note_early_stop`): the command exits 128 +
    the signal with the trainer's line, not 0."""
    from mjxrestore.rl import run as R

    calls = []

    def pretrain_grid(config_files, overrides, force=False, sweep_file=None):
        calls.append(1)
        if len(calls) == 1:  # the first run is stopped at iteration 20, the second is not
            stop = stopping.GracefulStop("pre-training")
            stop.signum, stop.requested = signal.SIGTERM, True
            stopping.note_early_stop(stop, "iteration 20 of 400 saved in runs/x/checkpoints")
        return ["runs/x/policy.msgpack"]

    monkeypatch.setattr(R, "pretrain_grid", pretrain_grid)
    assert main(["pretrain", "train.run_dir=fresh"]) == 143
    line = capsys.readouterr().err.strip()
    assert line == ("mjxrestore pretrain: stopped by SIGTERM before the end: iteration 20 of 400 "
                    "saved in runs/x/checkpoints")
    assert main(["pretrain", "train.run_dir=fresh"]) == 0  # the note was taken with the first


def test_correct_stops_at_once_and_a_plain_ctrl_c_is_one_line(work, capsys, monkeypatch):
    """`correct` (seconds) stops where it is on the first signal; a command without a stop of
    its own (convert) gets one line for Ctrl-C, exit 130, and no temporary file is left."""
    import mjxrestore.pipeline as P
    from mjxrestore.motion.clip import Clip

    def correct_only(*a, **kw):
        os.kill(os.getpid(), signal.SIGTERM)
        pytest.fail("the signal did not stop the command")

    monkeypatch.setattr(P, "correct_only", correct_only)
    assert main(["correct", "walk.txt", "--out", "c", "--keypoints", "k.json"]) == 143
    line = capsys.readouterr().err.strip()
    assert line == ("mjxrestore correct: stopped by SIGTERM: nothing written (the correction "
                    "was not finished); run the same command again")
    assert not pathlib.Path("c").exists()

    def interrupted(self, path):
        raise KeyboardInterrupt

    before = snapshot(work)
    monkeypatch.setattr(Clip, "save", interrupted)
    assert main(["convert", "walk.txt", "new.npz"]) == 130
    assert "interrupted (Ctrl-C)" in capsys.readouterr().err
    assert snapshot(work) == before


def test_claim_run_dir_resume_or_force(tmp_path):
    """A trainer's folder holding a run: refused, taken as it is with resume, or emptied of
    that run's files (only those) with --force."""
    from mjxrestore.rl.run import run_files

    run = tmp_path / "run"
    (run / "checkpoints" / "4").mkdir(parents=True)
    (run / "metrics.jsonl").write_text("{}\n")
    (run / "policy_seed1.msgpack").write_bytes(b"x")
    (run / "run000").mkdir()
    (run / "run000" / "config.yaml").write_text("seed: 0\n")
    (run / "notes.txt").write_text("mine")
    assert outputs.claim_run_dir(tmp_path / "fresh", False, False, run_files) is None
    with pytest.raises(outputs.OutputError, match="run: holds a run"):
        outputs.claim_run_dir(run, False, False, run_files)
    before = snapshot(run)
    outputs.claim_run_dir(run, True, False, run_files)  # resume: nothing touched
    assert snapshot(run) == before
    outputs.claim_run_dir(run, False, True, run_files)
    assert sorted(p.name for p in run.iterdir()) == ["notes.txt"]


def test_interrupted_benchmark_keeps_the_clips_done(work, capsys, monkeypatch, motions_dir):
    """Ctrl-C during the first clip's stage: that clip is finished and written, the second is
    not started, the table is not written (it would be over part of the clips), exit 130."""
    from mjxrestore.bench import stages

    def ctrl_c(clip, info):
        os.kill(os.getpid(), signal.SIGINT)
        return clip

    monkeypatch.setitem(stages.STAGES, "ctrl_c", ctrl_c)
    clips = [str(motions_dir / "deepmimic" / f"humanoid3d_{n}.txt") for n in ("walk", "run")]
    assert main(["benchmark", "--clips", *clips, "--stages", "none,ctrl_c", "--out", "b",
                 "--max-frames", "12"]) == 130
    line = capsys.readouterr().err.strip().splitlines()[-1]
    assert line.startswith("mjxrestore benchmark: stopped by SIGINT: benchmark: stopped before "
                           "stage none of clip humanoid3d_run: kept clips/<name>.json of the 1 ")
    assert sorted(p.name for p in pathlib.Path("b").rglob("*")) == ["clips",
                                                                   "humanoid3d_walk.json"]
