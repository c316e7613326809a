"""Stage-2 parameter masks and knowledge insulation, checked on the real training loop."""
import sys
from pathlib import Path

import pytest
import torch
from safetensors.torch import load_file

sys.path.insert(0, str(Path(__file__).parent))
from synthetic_run import make_run  # noqa: E402

from train.config import tiny_config  # noqa: E402
from train.data import ActionDataset, action_inputs  # noqa: E402
from train.lora import is_lora_param  # noqa: E402
from train.model import ScoutVLA, is_action_param, is_adapter_param  # noqa: E402
from train.tokenizer import manifest_texts, train_tokenizer  # noqa: E402
from train.trainer import train  # noqa: E402
from pipeline.manifest import load_manifest  # noqa: E402


@pytest.fixture(scope="module")
def stage1(tmp_path_factory):
    root = tmp_path_factory.mktemp("s2")
    manifest = make_run(root / "run")
    train(manifest, root / "s1", tiny_config(steps=10, save_every=10), progress=False)
    return manifest, root


def _stage2(manifest, root, name, **kw):
    out = root / name
    train(manifest, out, tiny_config(stage=2, steps=8, save_every=1, keep_checkpoints=20, **kw),
          init=root / "s1", progress=False)
    return lambda s: load_file(str(out / "checkpoints" / f"step-{s:06d}" / "live.safetensors"))


def _changed(a, b):
    return {n for n in a if not torch.equal(a[n], b[n])}


def test_action_steps_move_only_the_action_expert(stage1):
    live = _stage2(*stage1, "ki")
    # steps 0-2 and 4-6 are action steps, 3 and 7 language steps (3:1)
    for s in (1, 2, 4, 5):
        before, after = live(s), live(s + 1)
        changed = _changed(before, after)
        assert changed, f"action step {s} changed nothing"
        assert all(is_action_param(n) for n in changed), sorted(n for n in changed if not is_action_param(n))
        assert any(n.startswith("action_expert.") for n in changed)


def test_language_steps_move_only_lora_and_adapter(stage1):
    live = _stage2(*stage1, "ki2")
    for s in (3, 7):
        changed = _changed(live(s), live(s + 1))
        assert not any(is_action_param(n) for n in changed)
        assert all(is_lora_param(n) or is_adapter_param(n) for n in changed), sorted(changed)[:5]
        assert any(is_lora_param(n) for n in changed) and any(is_adapter_param(n) for n in changed)
    # the base backbone is frozen throughout
    first, last = live(1), live(8)
    frozen = [n for n in first if not (is_action_param(n) or is_lora_param(n) or is_adapter_param(n))]
    assert frozen and all(torch.equal(first[n], last[n]) for n in frozen)


def test_no_ki_lets_action_steps_move_lora(stage1):
    live = _stage2(*stage1, "noki", knowledge_insulation=False)
    changed = _changed(live(1), live(2))
    assert any(is_lora_param(n) for n in changed)


def test_no_lora_language_steps_move_the_backbone(stage1):
    live = _stage2(*stage1, "nolora", lora=False)
    changed = _changed(live(3), live(4))
    assert not any(is_lora_param(n) for n in live(3))
    assert any(n.startswith("backbone.blocks.") for n in changed)
    assert not any(is_action_param(n) for n in changed)


def test_knowledge_insulation_zeroes_the_backbone_gradient(stage1):
    manifest, _ = stage1
    m = load_manifest(manifest)
    cfg = tiny_config()
    tok = train_tokenizer(manifest_texts(m), 300)
    ds = ActionDataset(m, "train", tok.to_json(), cfg.model.image_size, 10, cfg.model.max_question_tokens)
    batch = torch.utils.data.default_collate([ds[i] for i in range(4)])
    torch.manual_seed(0)
    model = ScoutVLA(cfg.model.__class__(**{**cfg.model.__dict__, "vocab_size": tok.vocab_size}))
    model.enable_lora(16, 16)
    inputs = action_inputs(batch, cfg.model.image_slots)
    for ki in (True, False):
        model.zero_grad(set_to_none=True)
        model.flow_loss(inputs, torch.Generator().manual_seed(0), knowledge_insulation=ki).backward()
        backbone = {n: p.grad for n, p in model.named_parameters() if not is_action_param(n)}
        nonzero = [n for n, g in backbone.items() if g is not None and bool(g.abs().sum() > 0)]
        if ki:
            assert nonzero == []
        else:
            assert any(is_lora_param(n) for n in nonzero) and any(n.startswith("vit.") for n in nonzero)
        assert any(p.grad is not None and bool(p.grad.abs().sum() > 0)
                   for n, p in model.named_parameters() if n.startswith("action_expert."))
