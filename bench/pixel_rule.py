"""Graded contact sheets: how each category's evidence looks at the pixel rule's sizes.

No offline reader exists for counting, states, defects, colours, activities or spatial relations,
so their minimums (``pipeline.world.evidence.PIXEL_RULES``) were set by looking: for every category,
real targets of the library are rendered at 224 x 224 with the camera on the evidence ring's
direction (25 degrees above the part's normal) and backed off so that the answering feature spans
a graded number of pixels; each tile is labelled with the size asked for, the size the rule
measures in the render, and the rule's verdicts (L legible, A answerable). Where a person first
makes the answer out is where ``answerable_px`` belongs; where it is plain, ``legible_px``. The
sheets go to ``docs/pixel_rule_<category>.jpg``.
"""
from __future__ import annotations

import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
GRADES = {
    "Object Counting": (1.5, 2, 2.5, 3, 4, 5, 7),
    "Defect Detection": (0.3, 0.4, 0.6, 0.8, 1.0, 1.5, 2.2),
    "Attribute Recognition": (1.5, 2, 3, 4, 6, 8, 12),
    "State Recognition": (4, 6, 8, 10, 14, 20, 28),
    "Activity Recognition": (12, 16, 20, 28, 40, 56, 80),
    "Spatial Reasoning": (4, 6, 10, 14, 20, 28, 36),
}
TARGETS_PER_SHEET = 4


def _examples(category: str, n: int):
    """Up to ``n`` scenes with a target of distinct kinds carrying a part of ``category``."""
    from pipeline.spec import ScenePlan, Spec
    from pipeline.world import build_scene
    from pipeline.world.scene import ENVIRONMENTS
    found = []
    for env in ENVIRONMENTS:
        for seed in range(12):
            scene = build_scene(ScenePlan(f"{env}-{seed:03d}", env, 100 + seed, 1), Spec())
            t = scene.targets[0]
            part = next((e for e in t.evidence if e.category == category), None)
            if part is not None and all(f[1].category != t.category for f in found):
                found.append((scene, t, part))
                break
        if len(found) >= n:
            break
    return found


def sheet(category: str, grades, path: Path) -> Path:
    import cv2

    from pipeline.files import write_atomic
    from pipeline.geometry import Camera, Pose
    from pipeline.spec import Spec
    from pipeline.stages.endpoints import _direction
    from pipeline.world import open_world
    from pipeline.world.evidence import PIXEL_RULES, foreshortening

    spec, cam = Spec(), Camera()
    rule = PIXEL_RULES[category]
    rows = []
    for scene, t, e in _examples(category, TARGETS_PER_SHEET):
        tiles = []
        with open_world(scene, spec) as w:
            for px in grades:
                d_hat = _direction(e.normal, 0.0, 25.0)
                d = cam.focal_px * e.feature_m * max(foreshortening(e, d_hat), 0.05) / px
                look = (np.asarray(e.centre) + np.asarray(t.centre)) / 2 if e.with_target else np.asarray(e.centre)
                pose = Pose.looking_at(look + d * d_hat, look)
                frame = w.render(pose, cam)
                pe = w.evidence(pose, cam, t.id, frame=frame).parts[e.name]
                im = cv2.cvtColor(frame.rgb, cv2.COLOR_RGB2BGR)
                cv2.rectangle(im, (0, 0), (223, 15), (255, 255, 255), -1)
                cv2.putText(im, f"{px:g} px asked, {pe.feature_px:.1f} measured {'L' if pe.legible else ''}"
                                f"{'A' if pe.answerable else ''}", (3, 11), cv2.FONT_HERSHEY_SIMPLEX, 0.36, (0, 0, 0), 1,
                            cv2.LINE_AA)
                tiles.append(im)
        label = np.full((20, 224 * len(grades), 3), 255, np.uint8)
        cv2.putText(label, f"{t.category}: {e.name} = {e.answer!r} (feature {e.feature_m:.3f} m)", (4, 14),
                    cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
        rows += [label, np.hstack(tiles)]
    head = np.full((26, 224 * len(grades), 3), 255, np.uint8)
    cv2.putText(head, f"{category}: answerable from {rule.answerable_px:g} px, legible from {rule.legible_px:g} px",
                (4, 18), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    ok, buf = cv2.imencode(".jpg", np.vstack([head] + rows), [cv2.IMWRITE_JPEG_QUALITY, 85])
    write_atomic(path, buf.tobytes())
    return path


def main() -> str:
    from pipeline.world.evidence import PIXEL_RULES
    t0 = time.perf_counter()
    lines = ["## The pixel rule's minimums (graded contact sheets)", "",
             "`python -m bench pixel_rule`: for each category without an offline reader, targets of the library "
             "rendered at 224x224 from the evidence ring's direction, backed off so the answering feature spans "
             "the sizes on each sheet; the minimums below were set by looking at them (text is calibrated against "
             "the OCR reader instead: `python -m bench legibility`).", "",
             "| category | feature | answerable from (px) | legible from (px) | sheet |",
             "| --- | --- | ---: | ---: | --- |"]
    feature = {"Object Counting": "the smallest item or gap", "Defect Detection": "a crack's stroke",
               "Attribute Recognition": "the coloured patch", "State Recognition": "the moving part",
               "Activity Recognition": "the whole person (projected extent)",
               "Spatial Reasoning": "the neighbour object (projected extent)"}
    for cat, grades in GRADES.items():
        slug = cat.split()[0].lower()
        sheet(cat, grades, DOCS / f"pixel_rule_{slug}.jpg")
        r = PIXEL_RULES[cat]
        lines.append(f"| {cat} | {feature[cat]} | {r.answerable_px:g} | {r.legible_px:g} | "
                     f"[docs/pixel_rule_{slug}.jpg](docs/pixel_rule_{slug}.jpg) |")
    lines += ["", f"Drawn in {time.perf_counter() - t0:.0f} s."]
    return "\n".join(lines)


if __name__ == "__main__":
    print(main())
