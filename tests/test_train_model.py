"""The compact model's masking and its config's compatibility with earlier checkpoints."""
import json

import pytest
import torch

from train.checkpoint import CKPT_FORMAT, build_model, read_checkpoint_meta
from train.config import Config, ModelConfig
from train.model import ScoutVLA


def _batch(cfg: ModelConfig, q_lens: list[int], seed: int = 0) -> dict:
    g = torch.Generator().manual_seed(seed)
    B, S, Q = len(q_lens), cfg.image_size, cfg.max_question_tokens
    q_mask = torch.arange(Q)[None] < torch.tensor(q_lens)[:, None]
    return {"images": torch.randint(0, 256, (B, cfg.image_slots, 3, S, S), dtype=torch.uint8, generator=g),
            "image_mask": torch.tensor([[True, True] + [False] * (cfg.image_slots - 2)] * B),
            "q_ids": torch.randint(1, cfg.vocab_size, (B, Q), generator=g) * q_mask, "q_mask": q_mask,
            "state": torch.randn(B, cfg.state_dim, generator=g)}


def test_a_samples_chunk_does_not_depend_on_the_padding_its_batch_needs():
    """A question's padding is cut to the batch's longest question; a sample flown alone (its own
    length) and beside a longer question (padded further) must get the same chunk."""
    torch.manual_seed(0)
    cfg = ModelConfig(image_size=32, vit_width=32, width=32, mlp_dim=64, expert_width=32,
                      expert_mlp_dim=64, head_dim=8, lm_adapter_dim=32)
    model = ScoutVLA(cfg).eval()
    pair = _batch(cfg, [5, 19])
    alone = {k: v[:1] for k, v in pair.items()}
    chunk = lambda b: model.sample_actions(b, torch.Generator().manual_seed(1), steps=3, noise_scale=0)[0]
    torch.testing.assert_close(chunk(alone), chunk(pair), atol=1e-5, rtol=1e-4)
    cache, valid = model.prefix(pair)
    assert valid.shape[1] == 2 * cfg.patches_per_image + 19 and cache[0][0].shape[2] == valid.shape[1]


def _write_config(folder, model: dict) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "config.json").write_text(json.dumps({"format": CKPT_FORMAT, "config": {"model": model}}))


def test_checkpoints_written_before_the_activation_field_keep_the_tanh_form(tmp_path):
    _write_config(tmp_path / "old", {"width": 64})
    meta = read_checkpoint_meta(tmp_path / "old")
    assert Config.from_dict(meta["config"]).model.mlp_activation == "gelu_tanh"
    assert build_model(meta).backbone.blocks[0].approximate == "tanh"
    _write_config(tmp_path / "new", {"mlp_activation": "gelu"})
    assert build_model(read_checkpoint_meta(tmp_path / "new")).action_expert.blocks[0].approximate == "none"
    assert ModelConfig().mlp_activation == "gelu"


def test_an_unknown_activation_is_refused_by_name():
    with pytest.raises(ValueError, match="model.mlp_activation"):
        Config.from_dict({"model": {"mlp_activation": "relu"}})
