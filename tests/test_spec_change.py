"""A changed spec over an existing, reviewed run asks first (``pipeline.spec_change``): it stops
before writing anything and says what it would rebuild; ``--rebuild`` goes ahead and keeps the
published dataset as a generation (``pipeline.generations``) until ``fgeqa gc``.

One run of the depot user scene (two targets) is built per module, with a review decision of
each kind in force, and copied for every test."""
from __future__ import annotations

import hashlib
import json
import re
from pathlib import Path

import pytest
import yaml

from conftest import STAGE_ROWS, copy_run, fgeqa, steps_done
from depot_scene import make_depot, tree_digest

from pipeline import cli
from pipeline.decisions import stale_decisions
from pipeline.errors import EXIT_OK, EXIT_SPEC_CHANGED

T0 = "depot-000/t0"


@pytest.fixture(scope="module")
def reviewed(tmp_path_factory):
    """The depot run, then an endpoint, a QA and an episode decision (two reviewers on the
    endpoint), then the same spec again so that they are applied."""
    base = tmp_path_factory.mktemp("respec")
    spec = make_depot(base / "depot")
    run = base / "run"
    r = fgeqa("run", spec, "--out", run, "--workers", "1", "--quiet", check=False)
    assert r.returncode == 0, r.stdout + r.stderr
    r3 = json.loads((run / "stages" / "3_endpoints" / "depot-000__t0.json").read_text())
    r4 = json.loads((run / "stages" / "4_trajectories" / "depot-000__t0.json").read_text())
    r5 = json.loads((run / "stages" / "5_qa" / "depot-000__t0.json").read_text())
    chosen = r3["candidates"][r3["selected"][0]]["id"]
    qa = next(g for g in r5["generated"] if g["filters"]["self_consistency"]["ok"])
    csvs = {"endpoints": f"item,decision\n{chosen},accept\n", "qa": f"item,decision\n{qa['id']},accept\n",
            "episodes": f"item,decision\n{r4['episodes'][0]['id']},accept\n"}
    for kind, text in csvs.items():
        (base / f"{kind}.csv").write_text(text)
        for who in (("alice", "bob") if kind == "endpoints" else ("alice",)):
            assert cli.main(["review", kind, str(run), "--reviewer", who, "--import", str(base / f"{kind}.csv")]) == 0
    r = fgeqa("run", spec, "--out", run, "--workers", "1", "--quiet", check=False)    # the same spec: no question
    assert r.returncode == 0 and "another spec" not in r.stdout + r.stderr, r.stdout + r.stderr
    assert not stale_decisions(run)
    return spec, run


@pytest.fixture
def run(reviewed, tmp_path):
    spec, src = reviewed
    return spec, copy_run(src, tmp_path / "run")


def variant(spec: Path, name: str, text: str = "", **sections) -> Path:
    """The spec with some sections' fields changed, beside it (its scene file is relative)."""
    data = yaml.safe_load(spec.read_text())
    for section, fields in sections.items():
        data.setdefault(section, {}).update(fields)
    path = spec.parent / f"{name}.yaml"
    path.write_text(text + yaml.safe_dump(data))
    return path


def snapshot(run: Path) -> dict:
    """Every file and folder of the run folder with its bytes' hash and modification time."""
    return {p.relative_to(run).as_posix(): (p.stat().st_mtime_ns,
                                            hashlib.sha256(p.read_bytes()).hexdigest() if p.is_file() else "dir")
            for p in sorted(run.rglob("*"))}


def run_cli(capsys, spec, run, *extra) -> tuple[int, str, str]:
    capsys.readouterr()
    rc = cli.main(["run", str(spec), "--out", str(run), "--workers", "1", "--quiet", *extra])
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_a_changed_field_stops_before_writing_and_says_what_it_would_rebuild(run, capsys):
    spec, run = run
    episodes = len(json.loads((run / "manifest.json").read_text())["episodes"])
    before = snapshot(run)
    rc, out, err = run_cli(capsys, variant(spec, "fov66", camera={"fov_deg": 66}), run)
    assert rc == EXIT_SPEC_CHANGED, out + err
    assert snapshot(run) == before, "nothing may be written"
    assert f"{run} was built from another spec ({run / 'spec.yaml'})" in err
    assert "  fields changed (old -> new):\n    camera.fov_deg: 70.0 -> 66.0\n  stages rebuilt: " in err
    assert ("stages rebuilt: initial views (2 targets), visibility filter (2 targets, through its inputs), "
            "endpoints + review (2 targets), trajectories (2 targets), QA + filters (2 targets, through its "
            "inputs), publish") in err
    assert f"published episodes replaced: {episodes} of {episodes} " in err
    assert "would go stale (unless their item comes out the same): endpoints 2, qa 1, episodes 1" in err
    assert "rerun with --rebuild" in err and f"`fgeqa gc {run}`" in err


def test_a_review_threshold_keeps_the_renders_and_their_decisions(run, capsys):
    """endpoints.min_unoccluded decides among the same renders: stage 3 reruns, its endpoint
    decisions stay valid; what follows reruns only where the selection changes."""
    spec, run = run
    rc, _, err = run_cli(capsys, variant(spec, "thr", endpoints={"min_unoccluded": 0.9}), run)
    assert rc == EXIT_SPEC_CHANGED
    assert "endpoints.min_unoccluded: 0.95 -> 0.9" in err
    assert "stages rebuilt: endpoints + review (2 targets), trajectories (2 targets, through its inputs)" in err
    assert "published episodes replaced: up to " in err
    assert "endpoints 0, qa 1, episodes 1" in err


def test_a_field_only_publish_reads_replaces_the_published_episodes(run, capsys):
    spec, run = run
    episodes = len(json.loads((run / "manifest.json").read_text())["episodes"])
    rc, _, err = run_cli(capsys, variant(spec, "split", splits={"test": 0.0}), run)
    assert rc == EXIT_SPEC_CHANGED
    assert "splits.test: 0.5 -> 0.0" in err and "stages rebuilt: publish\n" in err
    assert f"published episodes replaced: {episodes} of {episodes}" in err and "endpoints 0, qa 0, episodes 0" in err


def test_a_change_no_stage_builds_from_runs_without_asking(run, capsys):
    """A comment, a default written out, the fields in another order and a VLM timeout (where and
    how fast a model is reached, which no stage's key takes): nothing reruns, the shards stay."""
    spec, run = run
    shards = {p.name: p.read_bytes() for p in (run / "shards").glob("*.mcap")}
    data = yaml.safe_load(spec.read_text())
    data["camera"]["renderer"] = "tiny"                           # the default, written out
    data["annotators"] = {"qa_generation": {"timeout_s": 33.0}}
    same = spec.parent / "reordered.yaml"
    same.write_text("# the depot spec, tidied up\n" + yaml.safe_dump(dict(reversed(list(data.items())))))
    rc, out, err = run_cli(capsys, same, run)
    assert rc == EXIT_OK, out + err
    assert "only in fields no stage builds from (annotators.qa_generation.timeout_s): nothing rebuilt" in out
    rows = steps_done(out)
    assert all(rows[t] == 0 for t in STAGE_ROWS[:5]) and set(rows) == set(STAGE_ROWS) - {"expert corrections"}, rows
    assert {p.name: p.read_bytes() for p in (run / "shards").glob("*.mcap")} == shards
    assert json.loads((run / "manifest.json").read_text())["spec"]["annotators"]["qa_generation"]["timeout_s"] == 33.0
    assert not (run / "generations").exists()


def test_the_same_spec_resumes_as_before(run, capsys):
    spec, run = run
    before = tree_digest(run)
    rc, out, err = run_cli(capsys, spec, run)
    assert rc == EXIT_OK, out + err
    assert "spec" not in out.split("| stage |")[0] and not err
    assert set(steps_done(out).values()) == {0}
    assert tree_digest(run) == before and not (run / "generations").exists()


def test_rebuild_keeps_the_reviewed_generation_until_gc(run, capsys):
    spec, run = run
    old_manifest = (run / "manifest.json").read_bytes()
    old = json.loads(old_manifest)
    old_shards = {s["path"]: (run / s["path"]).read_bytes() for s in old["shards"]}
    fov = variant(spec, "fov66", camera={"fov_deg": 66})
    rc, out, err = run_cli(capsys, fov, run, "--rebuild")
    assert rc == EXIT_OK, out + err
    gen = run / "generations" / old["spec_hash"][:16]
    assert f"the previous dataset is kept in {gen} " in out
    # the check counted 2 endpoint decisions, 1 QA and 1 episode; the renders changed, so both
    # endpoint votes lapse; a QA or trajectory that came out the same keeps its decision
    stale = int(re.search(r"review decisions that no longer apply \((\d+);", out).group(1))
    assert 2 <= stale <= 4 and "review decisions that may go stale: 4;" in out
    assert re.search(rf"endpoints\s+alice\s+{T0}/c\d\d", out) and re.search(rf"endpoints\s+bob\s+{T0}/c\d\d", out)
    new = json.loads((run / "manifest.json").read_text())
    assert new["spec"]["camera"]["fov_deg"] == 66.0 and new["spec_hash"] != old["spec_hash"]
    # the old generation, byte for byte, and checkable on its own
    assert (gen / "manifest.json").read_bytes() == old_manifest
    assert {p: (gen / p).read_bytes() for p in old_shards} == old_shards
    info = json.loads((gen / "generation.json").read_text())
    assert info["replaced_by_spec_hash"] == new["spec_hash"] and info["episodes"] == len(old["episodes"])
    capsys.readouterr()
    assert cli.main(["verify", str(run)]) == 0
    out = capsys.readouterr().out
    assert f"verify: {len(new['shards'])} shards, {len(new['episodes'])} episodes" in out and "OK" in out
    assert "1 earlier one kept" in out
    assert cli.main(["verify", str(gen)]) == 0
    assert f"{len(old['episodes'])} episodes" in capsys.readouterr().out

    # the new spec is now the run's: a rerun of it resumes, and the old one asks in its turn
    rc, out, err = run_cli(capsys, fov, run)
    assert rc == EXIT_OK and set(steps_done(out).values()) == {0}, out + err
    rc, _, err = run_cli(capsys, spec, run)
    assert rc == EXIT_SPEC_CHANGED and "camera.fov_deg: 66.0 -> 70.0" in err

    # gc removes what the rebuild kept, and only that
    (run / "generations" / "mine").mkdir()
    (run / "generations" / "mine" / "notes.txt").write_text("not the toolkit's")
    capsys.readouterr()
    assert cli.main(["gc", str(run), "--dry-run"]) == 0
    assert f"would remove {gen} ({len(old['episodes'])} episodes" in capsys.readouterr().out and gen.is_dir()
    assert cli.main(["gc", str(run)]) == 0
    out = capsys.readouterr().out
    assert f"removed {gen} " in out and "left " in out and "mine" in out
    assert not gen.exists() and (run / "generations" / "mine" / "notes.txt").is_file()
    assert cli.main(["verify", str(run)]) == 0


def test_a_spec_file_of_the_run_that_cannot_be_read_counts_everything_as_rebuilt(run, capsys):
    spec, run = run
    (run / "spec.yaml").write_text("camera: [\n")
    before = snapshot(run)
    rc, _, err = run_cli(capsys, spec, run)
    assert rc == EXIT_SPEC_CHANGED and snapshot(run) == before
    assert f"{run / 'spec.yaml'} cannot be read as a spec of this toolkit" in err and "not valid YAML" in err
    assert "stages rebuilt: initial views (2 targets), visibility filter (2 targets), endpoints" in err
