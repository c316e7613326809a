"""`fgeqa train` bad input: one clear line naming the file/field, exit 2, nothing written."""
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_run import make_run  # noqa: E402

from pipeline.cli import main  # noqa: E402


def _err(capsys, argv):
    rc = main(argv)
    err = capsys.readouterr().err.strip()
    return rc, err


def test_bad_input(tmp_path, capsys):
    out = tmp_path / "out"
    rc, err = _err(capsys, ["train", str(tmp_path / "missing"), "--stage", "1", "--out", str(out)])
    assert rc == 2 and "no such manifest" in err and len(err.splitlines()) == 1
    manifest = make_run(tmp_path / "run", n_episodes=2, frames=12)
    rc, err = _err(capsys, ["train", str(manifest), "--stage", "2", "--out", str(out)])
    assert rc == 2 and "--init" in err
    cfg = tmp_path / "bad.yaml"
    cfg.write_text("model:\n  widht: 64\n")
    rc, err = _err(capsys, ["train", str(manifest), "--stage", "1", "--out", str(out), "--config", str(cfg)])
    assert rc == 2 and "bad.yaml" in err and "widht" in err
    rc, err = _err(capsys, ["train", str(manifest), "--stage", "2", "--out", str(out), "--init", str(tmp_path)])
    assert rc == 2 and "config.json" in err
    rc, err = _err(capsys, ["train", str(manifest), "--stage", "1", "--out", str(out), "--steps", "0"])
    assert rc == 2 and "--steps" in err
    assert not out.exists()
