"""Who judges: one interface per question the pipeline asks, each with interchangeable backends.

``build(question, cfg, cache_path)`` gives the annotator for one question of
``AnnotatorsConfig`` (``visibility``, ``qa_generation``, ``qa_verification``,
``counterfactual``, ``answerer``); ``build_panel(cfg, cache_path)`` the answer-judge panel.
Backends: ``oracle`` (the scene's ground truth, offline; ``annotators.oracle``), ``vlm`` (an
OpenAI-compatible chat-completions server; ``annotators.vlm``) and ``ocr`` (an OCR reader on the
view's pixels deciding Text Recognition together with the oracle's geometry; ``annotators.ocr``;
``qa_verification``, ``counterfactual`` and ``answerer`` only). ``cache_path`` is the SQLite
response cache of the VLM backend (ignored by the oracle); ``None`` disables caching.
"""
from __future__ import annotations

from pathlib import Path

from .base import (QA, Answerer, CounterfactualChecker, Judge, PanelScore, QAGenerator,
                   QAVerifier, Verdict, View, VisibilityAnnotator)
from .config import OCR_QUESTIONS, QUESTIONS, AnnotatorConfig, AnnotatorsConfig, JudgePanelConfig, preflight

__all__ = ["QA", "View", "Verdict", "PanelScore", "VisibilityAnnotator", "QAGenerator",
           "QAVerifier", "CounterfactualChecker", "Answerer", "Judge", "AnnotatorConfig",
           "AnnotatorsConfig", "JudgePanelConfig", "build", "build_panel", "preflight", "QUESTIONS"]

_ORACLES = {
    "visibility": "OracleVisibility",
    "qa_generation": "OracleQAGenerator",
    "qa_verification": "OracleQAVerifier",
    "counterfactual": "OracleCounterfactual",
    "answerer": "OracleAnswerer",
}
_OCRS = {
    "qa_verification": "OCRQAVerifier",
    "counterfactual": "OCRCounterfactual",
    "answerer": "OCRAnswerer",
}
_VLMS = {
    "visibility": "VLMVisibility",
    "qa_generation": "VLMQAGenerator",
    "qa_verification": "VLMQAVerifier",
    "counterfactual": "VLMCounterfactual",
    "answerer": "VLMAnswerer",
}


def build(question: str, cfg: AnnotatorConfig, cache_path: Path | None = None):
    """The annotator answering ``question`` (one of ``QUESTIONS``) with the backend of ``cfg``."""
    if question not in _ORACLES:
        raise ValueError(f"annotators: unknown question {question!r}; one of {', '.join(QUESTIONS)}")
    if cfg.backend == "oracle":
        from . import oracle
        return getattr(oracle, _ORACLES[question])()
    if cfg.backend == "ocr":
        if question not in _OCRS:
            raise ValueError(f"annotators.{question}.backend: 'ocr' answers only {', '.join(OCR_QUESTIONS)} "
                             f"(it reads text in a view); use oracle or vlm for {question}")
        from . import ocr
        return getattr(ocr, _OCRS[question])()
    from . import vlm
    return getattr(vlm, _VLMS[question])(cfg, cache_path)


def build_judge(cfg: AnnotatorConfig, cache_path: Path | None = None, semantic: bool = False) -> Judge:
    if cfg.backend == "ocr":
        raise ValueError("annotators.judges: backend 'ocr' reads text in views and cannot score answers; "
                         "use oracle or vlm judges")
    if cfg.backend == "oracle":
        from .judges import OfflineJudge
        if semantic:
            from .semantic import SemanticJudge
            return SemanticJudge()
        return OfflineJudge()
    from .vlm import VLMJudge
    return VLMJudge(cfg, cache_path)


def build_panel(cfg: JudgePanelConfig, cache_path: Path | None = None):
    """The judge panel of ``cfg`` (``annotators.judges.JudgePanel``)."""
    from .judges import JudgePanel
    judges = [build_judge(j, cache_path, cfg.semantic) for j in cfg.judges]
    seen: dict[str, int] = {}
    for j in judges:                       # distinct names for agreement reports
        n = seen.get(j.name, 0)
        seen[j.name] = n + 1
        if n:
            j.name = f"{j.name}#{n + 1}"
    return JudgePanel(judges)
