"""The OCR backend: a real RapidOCR engine reading real pybullet renders of a library car, the
matching rule, and the three annotators deciding Text Recognition with the geometry oracle."""
from __future__ import annotations

import dataclasses
import pickle
import sys

import numpy as np
import pytest
import trimesh

import annotators
from annotators import AnnotatorConfig, View
from annotators import ocr
from annotators.ocr import Reading, central_line, read_text, reads_answer, text_lines
from annotators.oracle import OracleQAGenerator
from pipeline.geometry import Camera
from pipeline.shards import decode_jpeg, encode_jpeg
from pipeline.world.legibility import glyph_pixels, text_parts, viewing_pose
from pipeline.world.scene import Body, Part, Scene
from pipeline.world.simulator import World
from pipeline.world.targets import build_target

pytest.importorskip("rapidocr_onnxruntime")

CAM = Camera()          # 224 x 224, 70 degrees, focal 160 px: the shards' frames
OCR = AnnotatorConfig(backend="ocr")


# -- the matching rule and lines (no engine) ------------------------------------------------------

@pytest.mark.parametrize("reading,answer,says", [
    ("HN4 76U", "hn4 76u", True), ("HN476U", "hn4 76u", True), ("hn4-76u.", "HN4 76U", True),
    ("EX: 355", "ex 355", True), ("NO PARKING ZONE", "no parking", True), ("7-19 H", "7-19 h", True),
    ("ICH6879", "ch 6879", True),                   # the plate's band read as an I, glued on
    ("HNN4 776", "hn4 76u", False), ("RMGU 4222", "rmgu 422238", False), ("HN4 76V", "hn4 76u", False),
    ("HN4 7 6U", "hn4 76u", True), ("H N4 76", "hn4 76u", False), ("SH0E REPAIR", "shoe repair", False),
    ("50", "5", False), ("5", "5", True), ("NO 5", "5", True), ("35 7", "57", False), ("EX 355", "ex3", False),
    ("", "hn4 76u", False), ("HN4 76U", "", False), ("PIER 3 DOCK", "dock", True), ("DOCKS", "dock", True)])
def test_reads_answer(reading, answer, says):
    assert reads_answer(reading, answer) is says


def _r(text, x0, y0, x1, y1, conf=0.9):
    return Reading(text, conf, ((x0, y0), (x1, y0), (x1, y1), (x0, y1)))


def test_lines_join_neighbouring_boxes_and_the_central_one_is_reported():
    far_left = _r("PIER 3", 5, 20, 60, 32, 0.99)
    ex, num = _r("EX", 90, 105, 110, 117), _r("355", 116, 104, 140, 118, 0.8)
    below = _r("7", 100, 180, 108, 192)
    lines = text_lines([num, below, far_left, ex])
    assert [l.text for l in lines] == ["PIER 3", "EX 355", "7"]
    assert lines[1].confidence == pytest.approx(0.85)
    assert reads_answer([num, ex], "ex 355")          # reading order, not detection order
    assert central_line([far_left, ex, num, below], (224, 224, 3)).text == "EX 355"
    assert central_line([], (224, 224, 3)) is None


# -- renders of a library car ---------------------------------------------------------------------

def _scene():
    bodies, target = build_target("car", np.random.default_rng(3), "ocr/t0", (0.0, 0.0, 0.0), 0.7)
    ground = Body("ground", "ground", [Part("ground", trimesh.creation.box(
        (40, 40, 0.02), transform=trimesh.transformations.translation_matrix([0, 0, -0.01])), (0.45, 0.45, 0.42, 1))])
    return Scene("ocr-test", "urban_block", 0, [ground] + bodies, [target]), bodies, target


@pytest.fixture(scope="module")
def car():
    """Views of the rear plate: close (glyphs ~12 px), from 3 m (glyphs ~4 px: not legible by the
    pixel rule, and a geometry that called it legible would be wrong), from a start position 11 m
    away, and of the whole car from above."""
    scene, bodies, target = _scene()
    (plate,) = text_parts(target, bodies)
    ev = plate.evidence
    poses = {"close": viewing_pose(ev.centre, ev.normal, 0.9, azimuth_deg=10, elevation_deg=12),
             "counted": viewing_pose(ev.centre, ev.normal, 3.0),
             "start": viewing_pose(ev.centre, ev.normal, 11.0, azimuth_deg=25, elevation_deg=25),
             "above": viewing_pose(target.centre, ev.normal, 3.5, azimuth_deg=60, elevation_deg=55)}
    views = {}
    with World(scene) as w:
        for name, pose in poses.items():
            frame = w.render(pose, CAM)
            rgb = decode_jpeg(encode_jpeg(frame.rgb))          # as the shards store frames
            views[name] = View(rgb=rgb, pose=pose, camera=CAM, target=target,
                               evidence=w.evidence(pose, CAM, target.id, frame=frame), view_id=f"ocr-test/{name}")
    return plate, views


def test_reader_reads_the_plate_close_up_and_not_from_afar(car):
    plate, views = car
    assert glyph_pixels(plate.cap_height, 0.9, CAM.focal_px, 12) > 11
    close = read_text(views["close"].rgb)
    assert reads_answer(close, plate.evidence.answer), close
    assert all(0 <= x <= 224 and 0 <= y <= 224 for r in close for x, y in r.box)
    assert all(0.5 <= r.confidence <= 1.0 for r in close)
    for far in ("counted", "start"):
        assert not reads_answer(read_text(views[far].rgb), plate.evidence.answer)


def test_reader_is_deterministic_and_reads_nothing_in_a_blank_frame(car):
    _, views = car
    assert read_text(views["close"].rgb) == read_text(views["close"].rgb.copy())
    assert read_text(np.full((224, 224, 3), 128, np.uint8)) == []
    with pytest.raises(ValueError, match="uint8 RGB"):
        read_text(np.zeros((224, 224), np.float32))


def _qas(view):
    qas = OracleQAGenerator().generate([view])[0]
    return {q.category: q for q in qas}


def _geometry_says(view, legible: bool):
    """The same frame with the geometry's verdict on every part replaced (a disagreement)."""
    return dataclasses.replace(view, evidence=dataclasses.replace(view.evidence, parts={
        n: dataclasses.replace(p, legible=legible, answerable=legible) for n, p in view.evidence.parts.items()}))


def test_verify_needs_the_geometry_and_the_reader(car):
    plate, views = car
    close, start = views["close"], views["start"]
    assert close.evidence.parts["rear_plate"].legible
    assert not views["counted"].evidence.parts["rear_plate"].legible      # the pixel rule agrees with the reader
    # a geometry that calls the 4 px glyphs legible: the reader does not read them
    counted = _geometry_says(views["counted"], True)
    assert not start.evidence.parts["rear_plate"].legible
    text = _qas(close)["Text Recognition"]
    ver = annotators.build("qa_verification", OCR)
    v_close, v_counted, v_start = ver.verify([(close, text), (counted, text), (start, text)])
    assert v_close.ok and v_close.label == "verified" and v_close.source == "ocr"
    assert v_close.checks["geometry"] and v_close.checks["reader"]
    assert reads_answer(v_close.checks["read"], plate.evidence.answer)
    # disagreement: kept on the verdict, and not verified
    assert not v_counted.ok and v_counted.label == "not read"
    assert v_counted.checks["geometry"] is True and v_counted.checks["reader"] is False
    assert not v_start.ok and v_start.checks == {"geometry": False, "reader": False, "read": v_start.checks["read"]}
    # a wrong answer is not verified even where the plate is read
    wrong = dataclasses.replace(text, answer="ab2 34c")
    assert not ver.verify([(close, wrong)])[0].ok


def test_other_categories_defer_to_the_oracle(car):
    _, views = car
    above = views["above"]
    others = [q for c, q in _qas(above).items() if c != "Text Recognition"]
    assert {q.category for q in others} == {"State Recognition", "Attribute Recognition"}
    items = [(v, q) for v in views.values() for q in others]
    for question, call in (("qa_verification", "verify"), ("counterfactual", "answerable")):
        got = getattr(annotators.build(question, OCR), call)(items)
        assert got == getattr(annotators.build(question, AnnotatorConfig()), call)(items)
        assert all(v.checks == {} and v.source == "oracle" for v in got)
    assert any(v.ok for v in annotators.build("qa_verification", OCR).verify(items))


def test_counterfactual_is_answerable_if_either_says_so(car):
    plate, views = car
    close, start = views["close"], views["start"]
    text = _qas(close)["Text Recognition"]
    cf = annotators.build("counterfactual", OCR)
    far, near = cf.answerable([(start, text), (close, text)])
    assert not far.ok and far.checks["geometry"] is False and far.checks["reader"] is False
    assert near.ok and near.checks["geometry"] and near.checks["reader"]
    # the pixels alone: the same frame with the geometry saying the plate is not legible
    (v,) = cf.answerable([(_geometry_says(close, False), text)])
    assert v.ok and v.checks["geometry"] is False and v.checks["reader"] is True


def test_answerer_reads_text_and_defers_the_rest(car):
    plate, views = car
    close, start = views["close"], views["start"]
    qas = _qas(close)
    text, hood = qas["Text Recognition"], _qas(views["above"])["State Recognition"]
    ans = annotators.build("answerer", OCR)
    out = ans.answer([(close, text.question), (start, text.question), (None, text.question),
                      (close, hood.question), (None, hood.question)])
    assert reads_answer(out[0], plate.evidence.answer) and out[0] == out[0].lower()
    assert out[1] == "unknown" or not reads_answer(out[1], plate.evidence.answer)
    assert out[2] == "unknown" and out[4] == "unknown"
    assert out[3] == annotators.build("answerer", AnnotatorConfig()).answer([(close, hood.question)])[0]
    assert ans.answer([(views["above"], hood.question)]) == [hood.answer]


def test_annotators_pickle_and_build_their_engine_lazily(car):
    _, views = car
    ver = annotators.build("qa_verification", OCR)
    clone = pickle.loads(pickle.dumps(ver))
    text = _qas(views["close"])["Text Recognition"]
    assert clone.verify([(views["close"], text)])[0].ok
    with pytest.raises(ValueError, match="'ocr' answers only"):
        annotators.build("visibility", OCR)


def test_missing_package_is_a_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "rapidocr_onnxruntime", None)     # import fails
    cfg = ocr.ReaderConfig(det_side=64)                                   # an engine not built yet
    monkeypatch.setattr(ocr, "_ENGINES", {})
    with pytest.raises(ocr.OCRUnavailable, match="rapidocr-onnxruntime"):
        read_text(np.zeros((32, 32, 3), np.uint8), cfg)
