"""Short-answer normalisation shared by the offline judge and the oracle's consistency checks.

``normalise`` lowercases, drops punctuation and articles, maps number words to digits
("three" -> "3", "twenty one" -> "21") and folds colour and unit synonyms ("grey" -> "gray",
"metres" -> "m"), so answers that mean the same compare equal as token lists.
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


def same_answer(a: str, b: str) -> bool:
    return normalise(a) == normalise(b)
