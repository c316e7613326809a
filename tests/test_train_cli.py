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


def test_every_shipped_config_loads():
    """Each YAML under train/configs/ names only fields that exist, with valid values, and says
    how to use it."""
    import pytest
    from train.config import Config, load_config_file
    configs = sorted((Path(__file__).parents[1] / "train" / "configs").glob("*.yaml"))
    assert configs
    for path in configs:
        cfg = Config.from_dict(load_config_file(path), str(path))
        assert isinstance(cfg, Config)
        assert "# Use:" in path.read_text(), f"{path.name} does not say how to use it"
    with pytest.raises(Exception):
        Config.from_dict({"model": {"widht": 1}}, "bad.yaml")
    # a variant that extends another is that config with its own fields on top
    here = Path(__file__).parents[1] / "train" / "configs"
    more, detour = (Config.from_dict(load_config_file(here / f"{n}.yaml")) for n in ("target_more", "detour_more"))
    assert detour.data.detour_repeat == 3 and detour.replace(data={"detour_repeat": 1}) == more
