"""The docs state the rules that turn force samples into figures as the code applies them (issue 30).

1. ``docs/experiment.md`` and ``docs/analysis.md`` carry :func:`pcnl_rig.analysis.rules.rules_markdown` between its
   markers, exactly: the table is generated from the live constants and functions, never typed.
2. No doc (README.md, docs/*.md) states one of the rules that drifted before in words that contradict the code: a
   noise band of another σ than detection's, a puncture as a percentage drop, headline figures smoothed over a fixed
   number of samples, a puncture needing a running peak of some size.
"""

from __future__ import annotations

import difflib
import re
import shutil
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
from docs_commands import DOC_FILES, ROOT

from pcnl_rig.analysis import detection, rules

WRITE = ".venv/bin/python -m pcnl_rig.analysis.rules --write"


def _block(text: str) -> str:
    lines = text.splitlines(keepends=True)
    begin = [i for i, line in enumerate(lines) if line.strip() == rules.BEGIN]
    end = [i for i, line in enumerate(lines) if line.strip() == rules.END]
    assert len(begin) == 1 and len(end) == 1 and begin[0] < end[0], f"markers: {rules.BEGIN} … {rules.END}"
    return "".join(lines[begin[0] + 1:end[0]])


@pytest.mark.parametrize("doc", rules.DOCS)
def test_the_docs_rules_block_is_the_codes(doc: str) -> None:
    shown, live = _block((ROOT / doc).read_text(encoding="utf-8")), rules.rules_markdown()
    diff = "".join(difflib.unified_diff(shown.splitlines(keepends=True), live.splitlines(keepends=True),
                                        f"{doc} (block)", "rules_markdown()"))
    assert shown == live, f"{doc}: the rules block differs from the code; run: {WRITE}\n{diff}"


def test_every_rule_names_code_that_exists_and_renders() -> None:
    for rule in rules.RULES:
        assert rule.value() and "`pcnl_rig/" in rule.where(), rule.rule
    with pytest.raises(AttributeError):
        rules.resolve("analysis.detection:NO_SUCH_RULE")
    # A dataclass field's default and a parameter's default are read from the code, not copied.
    assert rules.resolve("analysis.phases:SegmentOptions.knee_ratio") == 0.25
    assert rules.resolve("analysis.detection:smoothing_samples(target_n)") == detection.DEFAULT_CONTACT_N


def test_the_table_follows_a_changed_constant(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(detection, "BAND_SIGMAS", 4.5)
    assert "| 4.5 σ of the smoothed force" in rules.rules_markdown()


def test_check_and_write(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for doc in rules.DOCS:
        (tmp_path / doc).parent.mkdir(parents=True, exist_ok=True)
        shutil.copy(ROOT / doc, tmp_path / doc)
    assert rules.main(["--check", "--root", str(tmp_path)]) == 0
    stale = tmp_path / rules.DOCS[0]
    stale.write_text(stale.read_text(encoding="utf-8").replace("| 5 σ", "| 4.5 σ"), encoding="utf-8")
    assert rules.main(["--check", "--root", str(tmp_path)]) == 1
    assert "--write" in capsys.readouterr().out
    assert rules.main(["--write", "--root", str(tmp_path)]) == 0
    assert stale.read_text(encoding="utf-8") == (ROOT / rules.DOCS[0]).read_text(encoding="utf-8")
    assert rules.main(["--check", "--root", str(tmp_path)]) == 0
    stale.write_text("no markers here\n", encoding="utf-8")
    assert rules.main(["--check", "--root", str(tmp_path)]) == 2
    assert "rules:begin" in capsys.readouterr().out


@dataclass(frozen=True)
class Drift:
    """A statement of a rule, in words, that contradicts the code: ``pattern`` in a sentence that ``about`` matches,
    wrong when ``wrong`` says so of the match."""

    name: str
    about: str
    pattern: str
    wrong: Callable[[re.Match[str]], bool] = lambda _: True


DRIFTS = (
    Drift(f"a noise band of another σ than detection's BAND_SIGMAS ({detection.BAND_SIGMAS:g})",
          r"noise band|no-contact|contact check", r"(\d+(?:\.\d+)?)\s*σ\b",
          lambda m: float(m.group(1)) != detection.BAND_SIGMAS),
    Drift("a puncture as a percentage drop (the drop is a force: the band, with a floor in N)", r"punctur",
          r"\d+(?:\.\d+)?\s*%\s*(?:drop|fall|decline)|(?:drop|fall)s?\s+(?:of|by)\s+\d+(?:\.\d+)?\s*%"),
    Drift("figures smoothed over a fixed number of samples (the window is matched to the noise)",
          r"peak|punctur|headline|figure", r"\b\d+-sample (?:moving )?(?:mean|average|peak|smoothing)"),
    Drift("a puncture that needs a running peak of some size (no such rule)", r"punctur", r"running peak of"),
)


def _sentences(text: str) -> Iterator[tuple[int, str]]:
    """(line, sentence) of a markdown text: prose paragraphs split at full stops, a table row each."""
    para: list[tuple[int, str]] = []
    for number, line in enumerate([*text.splitlines(), ""], start=1):
        if line.lstrip().startswith("|"):
            yield number, line
        elif line.strip():
            para.append((number, line.strip()))
            continue
        if para:
            joined = " ".join(s for _, s in para)
            starts = [0]  # where each line of the paragraph starts in ``joined``
            for _, s in para[:-1]:
                starts.append(starts[-1] + len(s) + 1)
            for m in re.finditer(r"\S.*?(?:[.;:](?=\s+[A-Z*`(\-])|$)", joined):
                yield para[max(i for i, at in enumerate(starts) if at <= m.start())][0], m.group(0)
            para = []


def _drifts(text: str) -> list[str]:
    found = []
    for line, sentence in _sentences(text):
        for drift in DRIFTS:
            if re.search(drift.about, sentence, re.IGNORECASE):
                found += [f"line {line}: {drift.name}: {m.group(0)!r} in {sentence[:160]!r}"
                          for m in re.finditer(drift.pattern, sentence) if drift.wrong(m)]
    return found


@pytest.mark.parametrize("doc", DOC_FILES, ids=lambda p: p.name)
def test_no_doc_states_a_rule_the_code_does_not_apply(doc: Path) -> None:
    found = _drifts(doc.read_text(encoding="utf-8"))
    assert not found, f"{doc.relative_to(ROOT)} contradicts the code (refer to the rules table instead):\n" + \
        "\n".join(found)


@pytest.mark.parametrize("phrase", [
    # The sentences of issue 30, as the docs had them.
    "Headline figures come from the insert phase's (depth, axial force) samples, after a 5-sample moving mean:",
    "- **puncture**: the first 30 % drop from a running peak of at least 0.5 N. Its depth is the depth of that peak.",
    "The no-contact check (`experiment/contact_check.py`) compares the insertion's force below the site's surface\n"
    "with the noise band measured at zeroing (4.5 σ of a 10-sample and of a whole-insertion moving mean).",
])
def test_the_drift_check_catches_the_issues_sentences(phrase: str) -> None:
    assert _drifts(phrase)


def test_the_drift_check_passes_what_the_code_says() -> None:
    assert not _drifts(f"The noise band is {detection.BAND_SIGMAS:g} σ of the smoothed force. A puncture drops by at "
                       "least the band. Its largest sample: up to 4.5 σ off, but for ~1 in 10⁵.")
