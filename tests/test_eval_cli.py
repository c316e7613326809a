"""``fgeqa eval`` end to end on the tiny depot run: baselines, a plug-in policy, a trained checkpoint,
determinism, the reports, and bad input."""
import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest
import yaml
from PIL import Image

sys.path.insert(0, str(Path(__file__).parent))
from depot_scene import make_depot  # noqa: E402
from pipeline.errors import EXIT_INCOMPLETE  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

PLUGIN = textwrap.dedent('''
    import numpy as np
    from train.eval import EvalPolicy

    class Dive(EvalPolicy):
        """Flies straight down into the ground."""
        needs_image = False
        def act(self, obs):
            return {"commands": np.tile([0.0, 0.0, -1.0, 0.0, 0.0], (10, 1)), "stop": np.zeros(10)}

    class Parrot(EvalPolicy):
        """Stays, looks at each re-plan's image, and answers with its own (fixed) head."""
        answers = True
        def act(self, obs):
            assert obs["rgb"].dtype == np.uint8 and obs["rgb"].ndim == 3
            return {"commands": np.zeros((1, 5)), "stop": np.ones(1)}
        def answer(self, rgb, question):
            return "kx4 27b" if rgb is not None else "no idea"   # None: Table 3's no-image column

    class Threads(EvalPolicy):
        """Stays, and answers with the number of torch threads it flies with."""
        answers = True
        needs_image = False
        def act(self, obs):
            import torch
            self.threads = torch.get_num_threads()
            return {"commands": np.zeros((1, 5)), "stop": np.ones(1)}
        def answer(self, rgb, question):
            return f"{self.threads} threads"
''')


def fgeqa(*args, env_extra=None):
    env = dict(os.environ, PYTHONUNBUFFERED="1", **(env_extra or {}))
    return subprocess.run([sys.executable, "-m", "pipeline.cli", *map(str, args)], cwd=ROOT, env=env,
                          capture_output=True, text=True)


@pytest.fixture(scope="module")
def depot(tmp_path_factory):
    root = tmp_path_factory.mktemp("evaldepot")
    spec = make_depot(root / "spec")
    r = fgeqa("run", spec, "--out", root / "run", "--workers", "1", "--quiet")
    assert r.returncode == 0, r.stdout + r.stderr
    (root / "plugins").mkdir()
    (root / "plugins" / "my_policies.py").write_text(PLUGIN)
    return root


@pytest.fixture(scope="module")
def baselines(depot):
    outs = []
    for k in range(2):
        out = depot / f"eval{k}"
        r = fgeqa("eval", depot / "run", "--policy", "expert,stay,blind,random", "--policy", "my_policies:Dive",
                  "--policy", "parrot=my_policies:Parrot", "--split", "all", "--seeds", "2", "--out", out,
                  "--workers", str(1 + k), "--quiet", env_extra={"PYTHONPATH": str(depot / "plugins")})
        assert r.returncode == 0, r.stdout + r.stderr
        outs.append(out)
    return outs


def _summary(metrics, name, key):
    v = metrics["policies"][name]["summary"][key]
    return None if v is None else v["mean"]


def test_baselines_behave(baselines):
    m = json.loads((baselines[0] / "metrics.json").read_text())
    assert m["items"] == 2 and m["seeds"] == [0, 1] and m["split"] == "all"
    assert _summary(m, "expert", "tdr") == 100.0
    assert _summary(m, "expert", "ssr") >= _summary(m, "stay", "ssr")
    assert _summary(m, "expert", "ssr") > _summary(m, "random", "ssr")
    for name in ("stay", "blind"):        # text questions: the initial view / no view cannot answer
        cats = m["policies"][name]["per_category"]
        assert cats["Text Recognition"]["qac"] == 0.0
    assert m["policies"]["blind"]["summary"]["tdr"] is None           # passive QA: "--"
    assert _summary(m, "stay", "atl") == 0.0
    ep = m["policies"]["expert"]["episodes"][0]
    assert ep["path_length_m"] == pytest.approx(ep["expert_path_length_m"], rel=1e-3)
    assert ep["answer_source"] == "shared" and ep["evidence_legible"]
    # evidence-grounded SSR: the expert's right answers rest on legible evidence; a parrot's do not
    assert _summary(m, "expert", "ssr_evidence") == _summary(m, "expert", "ssr") == 100.0


def test_plugin_policies(baselines):
    m = json.loads((baselines[0] / "metrics.json").read_text())
    dive = m["policies"]["Dive"]
    assert dive["type"] == "Policy" and dive["end_reasons"] == {"collision": 4}
    assert dive["collided_with"] == {"ground": 4} and all(e["collided_with"] == "ground" for e in dive["episodes"])
    assert all(e["collided_with"] == "" for e in m["policies"]["stay"]["episodes"])
    assert dive["summary"]["collision_rate"]["mean"] == 100.0
    parrot = m["policies"]["parrot"]
    assert parrot["answers"] == "own" and "shared_answerer" in parrot
    assert all(e["answer"] == "kx4 27b" for e in parrot["episodes"])
    assert parrot["summary"]["qac"]["mean"] == 100.0                  # its own (fixed) answers
    assert parrot["shared_answerer"]["summary"]["qac"]["mean"] == 0.0  # the initial view shows no plate
    # it stayed: its SSR is bounded by detection in the initial view, and none of it rests on evidence
    assert parrot["summary"]["ssr"]["mean"] == parrot["summary"]["tdr"]["mean"]
    assert parrot["summary"]["ssr_evidence"]["mean"] == 0.0
    t3 = m["terminal_view_answerability"]
    assert t3["answerers"] == ["shared", "blind", "parrot", "parrot:blind"]
    assert t3["rows"]["expert"]["shared"]["qac"] == 100.0 and t3["rows"]["expert"]["blind"]["qac"] == 0.0
    assert t3["rows"]["stay"]["parrot"]["qac"] == 100.0 and t3["rows"]["stay"]["parrot:blind"]["qac"] == 0.0
    assert t3["rows"]["stay"]["mean"]["qac"] == 50.0       # shared and parrot; no-image columns left out
    assert "blind" not in t3["rows"]


@pytest.mark.parametrize("workers", [1, 2])
def test_policies_fly_with_one_torch_thread_whatever_the_workers(depot, tmp_path, workers):
    # a trained model's float sums depend on the thread count: one thread everywhere keeps the
    # flights, and metrics.json, independent of --workers
    out = tmp_path / "threads"
    r = fgeqa("eval", depot / "run", "--policy", "my_policies:Threads", "--split", "all", "--seeds", "1",
              "--out", out, "--workers", str(workers), "--quiet", env_extra={"PYTHONPATH": str(depot / "plugins"),
                                                                           "OMP_NUM_THREADS": "2"})
    assert r.returncode == 0, r.stdout + r.stderr
    eps = json.loads((out / "metrics.json").read_text())["policies"]["Threads"]["episodes"]
    assert eps and all(e["answer"] == "1 threads" for e in eps)


def test_same_seeds_same_numbers(baselines):
    """The same seeds give the same bytes, flown in one process or by two workers."""
    a, b = ((o / "metrics.json").read_bytes() for o in baselines)
    assert a == b


def test_reports(baselines):
    out = baselines[0]
    t1 = (out / "table1.md").read_text().splitlines()
    assert t1[0] == ("| Type | Method | SSR (%) ↑ | evidence SSR (%) ↑ | TDR (%) ↑ | DT (m) ↓ | ATL (m) | QAS ↑ "
                     "| QAC (%) ↑ |")
    rows = {line.split("|")[2].strip(): line for line in t1[2:] if line.startswith("|")}
    assert set(rows) == {"expert", "stay", "blind", "random", "Dive", "parrot (own answers)",
                         "parrot (shared answerer)"}
    assert "100.00 ± 0.00" in rows["expert"] and rows["blind"].count("--") == 5
    t3 = (out / "table3.md").read_text()
    assert "| View source | Metric | oracle answerer |" in t3 and "parrot (own head)" in t3 and "parrot (own head), no image" in t3
    assert "QAC (%) by question category" in t3 and "| expert | Text Recognition | 100.0" in t3
    assert "QAC (%) per question category" in (out / "report.md").read_text()
    with Image.open(out / "trajectories.png") as im:
        assert im.size[0] > 300
    with Image.open(out / "rollouts.gif") as im:
        assert im.n_frames > 5
    assert not [p for p in out.parent.iterdir() if ".partial-" in p.name]


SHOUT = textwrap.dedent('''
    import numpy as np
    from train.eval import EvalPolicy

    class Shout(EvalPolicy):
        """Stays, and answers the depot's plate question right, in capitals."""
        answers = True
        def act(self, obs):
            return {"commands": np.zeros((1, 5)), "stop": np.ones(1)}
        def answer(self, rgb, question):
            return "KX4 27B."
''')


def test_failed_judges_never_flatter_the_scores(depot, tmp_path):
    """A panel of the offline judge and two VLM judges (the loopback server). Judge b fails on
    every item: the expert's items are still scored, by the other two, but flagged incomplete.
    Judge a also fails on Shout's answers: the lone offline judge (which would give them 5) does
    not decide them; they are unscored and count as 1 and not correct."""
    import shutil

    from vlm_server import VLMServer

    run = tmp_path / "run"
    shutil.copytree(depot / "run", run)
    (run / ".lock").unlink(missing_ok=True)
    (tmp_path / "plugins").mkdir()
    (tmp_path / "plugins" / "shout.py").write_text(SHOUT)
    m = json.loads((run / "manifest.json").read_text())
    n = sum(1 for e in m["episodes"] if e.get("qa"))
    assert {e["qa"][0]["answer"] for e in m["episodes"] if e.get("qa")} == {"kx4 27b"}
    with VLMServer() as srv:
        vlm = {"backend": "vlm", "endpoint": srv.endpoint, "max_retries": 0, "timeout_s": 5.0, "backoff_s": 0.0}
        m["spec"]["annotators"]["judges"] = {"judges": [{"backend": "oracle"}, dict(vlm, model="judge-a"),
                                                        dict(vlm, model="judge-b")]}
        (run / "manifest.json").write_text(json.dumps(m))
        srv.inject("500", times=10 ** 6, model="judge-b")
        srv.inject("500", times=10 ** 6, model="judge-a", match="Candidate: KX4 27B.")
        out = tmp_path / "eval"
        r = fgeqa("eval", run, "--policy", "expert", "--policy", "shout:Shout", "--split", "all", "--seeds", "1",
                  "--gif", "0", "--out", out, "--quiet", env_extra={"PYTHONPATH": str(tmp_path / "plugins")})
        # the reports are written, and the exit status says that judging was incomplete
        assert r.returncode == EXIT_INCOMPLETE, r.stdout + r.stderr
        last = r.stdout.strip().splitlines()[-1]
        assert "answers no quorum of judges scored" in last and "answers some judge failed on" in last, last
        assert srv.by_task.get("judge", 0) > 0
    metrics = json.loads((out / "metrics.json").read_text())
    assert metrics["lost"]["unscored_answers"] >= 1 and metrics["lost"]["panel_incomplete_answers"] >= 2
    assert metrics["lost"]["answers_failed"] == 0
    expert, shout = metrics["policies"]["expert"], metrics["policies"]["Shout"]
    seed = expert["per_seed"][0]
    assert seed["n"] == n and seed["unscored"] == 0 and seed["panel_incomplete"] == n
    assert seed["qas"] == 5.0 and seed["qac"] == 100.0
    seed = shout["per_seed"][0]
    assert seed["n"] == n and seed["unscored"] == n and seed["panel_incomplete"] == n
    assert seed["qas"] == 1.0 and seed["qac"] == 0.0 and seed["ssr"] == 0.0
    assert shout["summary"]["unscored"] == n and shout["summary"]["panel_incomplete"] == n
    for e in shout["episodes"]:
        assert e["answer"] == "KX4 27B." and e["scores"][0] == 5      # the offline judge alone said 5
        assert e["scored"] is False and e["score"] == 1.0 and e["correct"] is False
    t3 = metrics["terminal_view_answerability"]["rows"]["Shout"]["Shout"]
    assert t3["unscored"] == n and t3["qas"] == 1.0
    report = (out / "report.md").read_text()
    assert "| unscored | panel incomplete |" in report and "| Shout |" in report


def test_bad_input(depot, tmp_path, capsys):
    from pipeline.cli import main
    assert main(["eval", str(depot / "run"), "--policy", "randomm", "--split", "all", "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "--policy 'randomm'" in err and len(err.strip().splitlines()) == 1
    assert main(["eval", str(depot / "run"), "--policy", "stay", "--split", "val",   # the depot has no val split
                 "--out", str(tmp_path / "y")]) == 2
    assert "no episodes with QA in split 'val'" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "nowhere"), "--policy", "stay", "--out", str(tmp_path / "z")]) == 2
    assert "no such manifest" in capsys.readouterr().err
    assert main(["eval", str(depot / "run"), "--policy", "stay,stay", "--split", "all", "--out", str(tmp_path / "w")]) == 2
    assert "label one" in capsys.readouterr().err
    assert not any((tmp_path / d).exists() for d in "xyzw")


def test_checkpoint_policy(depot, tmp_path):
    """A tiny checkpoint trained with the trainer's CLI for a few steps: it flies and answers."""
    from pipeline.cli import main
    from train.config import tiny_config
    cfg = tiny_config(steps=4, save_every=4).to_dict()
    cfg["train"].pop("stage")
    (tmp_path / "tiny.yaml").write_text(yaml.safe_dump({"model": cfg["model"], "train": cfg["train"]}))
    run = depot / "run"
    assert main(["train", str(run), "--stage", "1", "--out", str(tmp_path / "s1"), "--config",
                 str(tmp_path / "tiny.yaml"), "--quiet"]) == 0
    assert main(["train", str(run), "--stage", "2", "--init", str(tmp_path / "s1"), "--out", str(tmp_path / "s2"),
                 "--config", str(tmp_path / "tiny.yaml"), "--quiet"]) == 0
    outs = []
    for k in range(2):
        out = tmp_path / f"e{k}"
        assert main(["eval", str(run), "--policy", f"s2={tmp_path / 's2'}", "--policy", f"s1={tmp_path / 's1'}",
                     "--split", "all", "--seeds", "1", "--max-steps", "30", "--gif", "0", "--out", str(out),
                     "--workers", str(1 + k), "--quiet"]) == 0
        outs.append(out)
    assert (outs[0] / "metrics.json").read_bytes() == (outs[1] / "metrics.json").read_bytes()
    m = json.loads((outs[0] / "metrics.json").read_text())
    s1, s2 = m["policies"]["s1"], m["policies"]["s2"]
    assert s1["type"] == "Stage-1 model" and s1["answers"] == "shared"
    assert s2["type"] == "Stage-2 model" and s2["answers"] == "own" and "shared_answerer" in s2
    for e in s1["episodes"] + s2["episodes"]:
        assert e["steps"] <= 30 and e["end"] in ("stop", "collision", "step_cap")
    assert m["terminal_view_answerability"]["answerers"] == ["shared", "blind", "s2", "s2:blind"]
    t2 = (outs[0] / "table2.md").read_text().splitlines()
    row1 = next(r for r in t2 if r.startswith("| s1 "))
    assert row1.count("--") == 4 and "--" not in next(r for r in t2 if r.startswith("| s2 "))
