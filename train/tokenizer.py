"""A byte-level BPE tokenizer trained on a manifest's training text (questions, answers, generic VQA).

Byte-level, so any answer string round-trips exactly; lower-cased, since answers are compared
case-insensitively. Saved as ``tokenizer.json`` beside the checkpoint.
"""
from __future__ import annotations

from pathlib import Path

from tokenizers import Tokenizer, decoders, models, normalizers, pre_tokenizers, trainers

PAD, UNK, BOS, EOS, SEP = "[PAD]", "[UNK]", "[BOS]", "[EOS]", "[SEP]"
SPECIALS = [PAD, UNK, BOS, EOS, SEP]


class TextTokenizer:
    """Thin wrapper: ids for questions and answers, with the special tokens the model uses."""

    def __init__(self, tok: Tokenizer):
        self.tok = tok
        self.pad_id, self.unk_id, self.bos_id, self.eos_id, self.sep_id = (
            tok.token_to_id(s) for s in SPECIALS)

    @property
    def vocab_size(self) -> int:
        return self.tok.get_vocab_size()

    def encode(self, text: str) -> list[int]:
        return self.tok.encode(text, add_special_tokens=False).ids

    def decode(self, ids) -> str:
        return self.tok.decode([int(i) for i in ids], skip_special_tokens=True).strip()

    def question(self, text: str, max_len: int) -> tuple[list[int], list[bool]]:
        """Question ids ending in [SEP], truncated and padded to ``max_len``."""
        ids = self.encode(text)[: max_len - 1] + [self.sep_id]
        mask = [True] * len(ids) + [False] * (max_len - len(ids))
        return ids + [self.pad_id] * (max_len - len(ids)), mask

    def answer(self, text: str, max_len: int) -> tuple[list[int], list[int], list[bool]]:
        """Decoder input ``[BOS] y`` and target ``y [EOS]``, padded to ``max_len``."""
        y = self.encode(text)[: max_len - 1]
        inp, tgt = [self.bos_id] + y, y + [self.eos_id]
        mask = [True] * len(inp) + [False] * (max_len - len(inp))
        pad = [self.pad_id] * (max_len - len(inp))
        return inp + pad, tgt + pad, mask

    def to_json(self) -> str:
        return self.tok.to_str()

    @staticmethod
    def from_json(text: str) -> "TextTokenizer":
        return TextTokenizer(Tokenizer.from_str(text))

    def save(self, path: str | Path) -> None:
        Path(path).write_text(self.to_json())

    @staticmethod
    def load(path: str | Path) -> "TextTokenizer":
        return TextTokenizer.from_json(Path(path).read_text())


def train_tokenizer(texts: list[str], vocab_size: int) -> TextTokenizer:
    tok = Tokenizer(models.BPE(unk_token=UNK))
    tok.normalizer = normalizers.Sequence([normalizers.NFKC(), normalizers.Lowercase()])
    tok.pre_tokenizer = pre_tokenizers.ByteLevel(add_prefix_space=False)
    tok.decoder = decoders.ByteLevel()
    trainer = trainers.BpeTrainer(vocab_size=vocab_size, special_tokens=SPECIALS, min_frequency=1,
                                  initial_alphabet=pre_tokenizers.ByteLevel.alphabet(),
                                  show_progress=False)
    tok.train_from_iterator(sorted(texts), trainer=trainer)
    return TextTokenizer(tok)


def manifest_texts(manifest: dict, vqa_samples: list[dict] | None = None, split: str = "train") -> list[str]:
    """The text the tokenizer learns from: the questions and answers of ``split`` (training only,
    so no merge is learnt from a held-out answer) and the generic VQA."""
    texts = []
    for ep in manifest["episodes"]:
        if ep.get("split") != split:
            continue
        for qa in ep.get("qa", []):
            texts += [qa["question"], qa["answer"]]
    for s in vqa_samples or []:
        texts += [s["question"], s["answer"]]
    return texts
