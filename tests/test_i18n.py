"""The page's message catalogues (static/js/i18n/<language>.js): every shipped language has
exactly English's keys, with the same {placeholders}; every key the pages use exists; the
protocol's languages are the catalogues shipped."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest

from study_protocol.schema import LANGUAGES, Protocol

STATIC = Path(__file__).resolve().parents[1] / "static"
CATALOGUES = STATIC / "js" / "i18n"
PLACEHOLDER = re.compile(r"\{(\w+)\}")


def catalogue(language: str) -> dict[str, str]:
    """The JSON below ``export default`` (the file's one statement)."""
    text = (CATALOGUES / f"{language}.js").read_text(encoding="utf-8")
    head, sep, body = text.partition("export default")
    assert sep and all(line.startswith("//") for line in head.splitlines() if line.strip())
    return json.loads(body.strip().removesuffix(";"))


def uses() -> tuple[set[str], set[str]]:
    """The keys the page's code and markup name: whole ones, and the prefixes of keys built
    at run time (``t(`objective.${...}`)``); tn(key) names key.one and key.other."""
    whole, prefixes = set(), set()
    code = [p for p in sorted((STATIC / "js").glob("*.js")) if p.name != "i18n.js"]
    sources = [*code, STATIC / "index.html"]
    for path in sources:
        text = path.read_text(encoding="utf-8")
        calls = re.findall(r"\b(tn|t|tHtml)\(\s*(?:\"([^\"]*)\"|`([^`]*)`)", text)
        for fn, plain, template in calls:
            key = plain or template
            if "${" in key:
                prefixes.add(key.split("${")[0])
            elif fn == "tn":
                whole |= {f"{key}.one", f"{key}.other"}
            else:
                whole.add(key)
        whole |= set(re.findall(r'data-i18n(?:-label)?="([^"]+)"', text))
    return whole, prefixes


def test_the_protocols_languages_are_the_catalogues_shipped():
    assert sorted(p.stem for p in CATALOGUES.glob("*.js")) == sorted(LANGUAGES)
    imports = (STATIC / "js" / "i18n.js").read_text()
    for language in LANGUAGES:
        assert f'from "./i18n/{language}.js"' in imports


@pytest.mark.parametrize("language", [x for x in LANGUAGES if x != "en"])
def test_every_language_has_exactly_englishs_keys_and_placeholders(language):
    english, other = catalogue("en"), catalogue(language)
    assert sorted(set(english) - set(other)) == [], f"{language} lacks these keys"
    assert sorted(set(other) - set(english)) == [], f"{language} has keys English lacks"
    for key, text in english.items():
        assert other[key].strip(), f"{language}: {key} is empty"
        assert set(PLACEHOLDER.findall(other[key])) == set(PLACEHOLDER.findall(text)), (
            f"{language}: {key} has other placeholders than English"
        )


def test_every_key_the_page_uses_exists_and_every_key_is_used():
    keys = set(catalogue("en"))
    whole, prefixes = uses()
    assert len(whole) > 50 and "say.moves" in whole and all(prefixes)
    assert sorted(whole - keys) == [], "the page uses keys the catalogue lacks"
    unused = [k for k in keys if k not in whole and not any(k.startswith(p) for p in prefixes)]
    assert unused == [], "keys no page uses"
    for prefix in prefixes:
        assert any(k.startswith(prefix) for k in keys), f"no key starts with {prefix}"


def test_a_language_not_shipped_is_a_schema_error_naming_the_shipped_ones():
    assert (
        Protocol(name="x").language == "en" and Protocol(name="x", language="de").language == "de"
    )
    with pytest.raises(ValueError, match=r"language 'fr' is not shipped.*'en', 'de'"):
        Protocol(name="x", language="fr")
