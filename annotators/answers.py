"""Short-answer normalisation: the one place answers are made comparable.

The rules are those of the VQA evaluation's answer processing (which OpenEQA's exact-match
baselines follow), with the toolkit's folds added:

- Unicode compatibility forms (NFKC), case (lower), punctuation (dropped; a point or hyphen
  between two digits, as in "1.5", is kept), thousands separators ("1,000" -> "1000"), articles
  ("a", "an", "the");
- number words to digits ("three" -> "3", "twenty one" -> "21", "none" -> "0", ordinals
  "3rd" -> "3"), a number glued to its unit split off ("12m" -> "12 m");
- colour and unit spellings folded (``SYNONYMS``: "grey" -> "gray", "metres" -> "m").

``tokens`` gives the normalised words, ``normalise`` them joined by spaces (for display and
word counts). Whitespace is not meaningful in an answer: ``same_answer`` compares ``compact``
forms, the tokens joined without spaces, so "pier3", "Pier 3", "pier-3" and "pier three" are one
answer (beyond the VQA rules, which keep "pier3" and "pier 3" apart). Everything that decides
whether two answers agree goes through ``same_answer`` or ``compact``: the oracle's
self-consistency check in stage 5, and the offline judge behind QAS, QAC and SSR
(``annotators.judges``). The OCR backend's reading rule (``annotators.ocr.reads_answer``) asks a
different question, whether a reading contains an answer, and is case-, space- and
punctuation-blind by its own construction; it keeps a plate's letter "A", which ``tokens`` would
drop as an article.
"""
from __future__ import annotations

import re
import unicodedata


ARTICLES = {"a", "an", "the"}

_UNITS = {"zero": 0, "one": 1, "two": 2, "three": 3, "four": 4, "five": 5, "six": 6, "seven": 7,
          "eight": 8, "nine": 9, "ten": 10, "eleven": 11, "twelve": 12, "thirteen": 13,
          "fourteen": 14, "fifteen": 15, "sixteen": 16, "seventeen": 17, "eighteen": 18,
          "nineteen": 19, "none": 0, "no": None, "single": 1, "pair": 2, "couple": 2, "dozen": 12}
_TENS = {"twenty": 20, "thirty": 30, "forty": 40, "fifty": 50, "sixty": 60, "seventy": 70,
         "eighty": 80, "ninety": 90}
_UNITS.pop("no")  # "no" is an answer, not a number

SYNONYMS = {
    # colours
    "grey": "gray", "greyish": "gray", "silver": "gray", "crimson": "red", "scarlet": "red",
    "navy": "blue", "azure": "blue", "golden": "yellow", "gold": "yellow", "violet": "purple",
    "beige": "tan", "ivory": "white", "offwhite": "white", "charcoal": "black",
    "colour": "color", "colours": "color", "colored": "color", "coloured": "color",
    # units
    "metre": "m", "metres": "m", "meter": "m", "meters": "m", "centimetre": "cm",
    "centimetres": "cm", "centimeter": "cm", "centimeters": "cm", "kilometre": "km",
    "kilometres": "km", "kilometer": "km", "kilometers": "km", "kph": "km/h", "kmh": "km/h",
    "feet": "ft", "foot": "ft", "inch": "in", "inches": "in", "percent": "%", "pct": "%",
    "kilograms": "kg", "kilogram": "kg", "kilo": "kg", "kilos": "kg", "tonnes": "t", "tonne": "t",
    "tons": "t", "ton": "t", "degrees": "deg", "degree": "deg", "°": "deg",
    # yes / no
    "yes": "yes", "yeah": "yes", "yep": "yes", "true": "yes", "nope": "no", "false": "no",
}


def _fold_numbers(tokens: list[str]) -> list[str]:
    out: list[str] = []
    i = 0
    while i < len(tokens):
        t = tokens[i]
        if t in _TENS:
            v = _TENS[t]
            if i + 1 < len(tokens) and tokens[i + 1] in _UNITS and 0 < _UNITS[tokens[i + 1]] < 10:
                v += _UNITS[tokens[i + 1]]
                i += 1
            out.append(str(v))
        elif t in _UNITS:
            out.append(str(_UNITS[t]))
        elif re.fullmatch(r"\d+(st|nd|rd|th)", t):
            out.append(re.sub(r"(st|nd|rd|th)$", "", t))
        else:
            out.append(t)
        i += 1
    return out


def tokens(text: str) -> list[str]:
    """Normalised tokens of an answer."""
    t = unicodedata.normalize("NFKC", str(text)).lower().replace("°", " deg ")
    t = t.replace("km/h", " kmh ").replace("%", " percent ")
    t = re.sub(r"(?<=\d),(?=\d{3}\b)", "", t)              # 1,000 -> 1000
    t = re.sub(r"(\d)(m|cm|km|kmh|kg|ft|in|t|deg|metres?|meters?)\b", r"\1 \2", t)  # 12m -> 12 m
    t = re.sub(r"[^\w\s.-]", " ", t)
    t = re.sub(r"(?<!\d)[.-]|[.-](?!\d)", " ", t)          # keep 1.5 and AB-12 style tokens only
    words = [w for w in t.split() if w and w not in ARTICLES]
    words = [SYNONYMS.get(w, w) for w in words]
    return _fold_numbers(words)


def normalise(text: str) -> str:
    return " ".join(tokens(text))


def compact(toks: list[str]) -> str:
    """Normalised tokens as one comparison key: whitespace between them carries no meaning."""
    return "".join(toks)


def same_answer(a: str, b: str) -> bool:
    """Whether two short answers are the same answer (the module docstring's rules)."""
    return compact(tokens(a)) == compact(tokens(b))
