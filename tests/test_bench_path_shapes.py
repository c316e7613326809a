"""bench.path_shapes replans a run's recorded flights with each path shape and flies drifted copies."""
from bench.path_shapes import measure, table
from pipeline.manifest import load_manifest


def test_the_linear_shape_replans_the_smoke_runs_own_flights(smoke_run):
    m = load_manifest(smoke_run)
    eps = [e for e in m["episodes"] if e["split"] == "train" and not e["perturbed"]]
    res = measure(smoke_run, "train", draws=3)
    assert res["episodes"] == len(eps) > 0
    # the smoke spec flies linear altitude: replanned from its recorded ends, the flights come out as recorded
    assert res["shapes"]["linear"]["frames"] == sum(e["frames"] for e in eps) / len(eps)
    for h in res["shapes"].values():
        assert h["flights"] == 3 * (len(eps) - h.get("no free path", 0))
    assert res["shapes"]["lift first"]["frames"] > res["shapes"]["held"]["frames"]
    rows = table(res).splitlines()
    assert len(rows) == 2 + 7 and rows[2].startswith("| linear |")
    ahead = res["shapes"]["held, 1 m margin, 25 deg look-ahead"]
    # the camera leading toward the way the UAV goes sees it more often
    assert 0 < ahead["blind steps"] < res["shapes"]["held, 1 m margin"]["blind steps"]
