"""The user documentation says what the repository holds.

Numbers quoted from committed results follow one convention, which these tests check: a measured number
is written in bold (`**466**`, or a group such as `**0.202 [0.185, 0.302]**`) inside a paragraph, list item
or table row that links the CSV it comes from (`[table_aggregates.csv](docs/results/reduced/...)`). Every
number inside bold in such a block must be a value of one of the CSVs it links, rounded as printed (`466`
matches 466.03; `0.50` matches 0.5; `7.5e-10` matches 7.502e-10). Bold numbers in a block that links no
CSV are refused too, so a quoted number cannot lose its source.

Also: every relative link in README.md points to a file of the repository, the README keeps its two
set-up commands as Makefile targets, and the command-line reference names every command and option.
"""

from __future__ import annotations

import csv
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent
# Pages that quote numbers from committed CSVs, each read with links relative to its own folder.
QUOTING_PAGES = ("README.md", "docs/index.md", "docs/results/index.md", "docs/results/answer/README.md")
# A number standing alone: not part of a word or a name such as HalfCheetah-6x1 or σ=30's "x2".
NUMBER = re.compile(r"(?<![\w.])-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?(?![\w.])")
BOLD = re.compile(r"\*\*(.+?)\*\*", re.S)
LINK = re.compile(r"\[[^\]]*\]\(([^)\s]+)\)")


def blocks(text: str) -> list[str]:
    """Paragraphs, list items (with their continuation lines) and table rows; fenced code is skipped."""
    out: list[str] = []
    current: list[str] = []
    fenced = False

    def flush() -> None:
        if current:
            out.append("\n".join(current))
            current.clear()

    for line in text.splitlines():
        if line.lstrip().startswith("```"):
            flush()
            fenced = not fenced
            continue
        if fenced:
            continue
        stripped = line.strip()
        if not stripped:
            flush()
        elif stripped.startswith("|"):
            flush()
            out.append(stripped)
        elif re.match(r"(?:[-*+]|\d+\.)\s", stripped) or stripped.startswith("#"):
            flush()
            current.append(stripped)
        else:
            current.append(stripped)
    flush()
    return out


def printed_matches(printed: str, value: float) -> bool:
    """Whether `value` prints as `printed` at the precision `printed` shows."""
    mantissa, _, exponent = printed.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    if exponent:
        return float(f"{value:.{decimals}e}") == float(printed)
    return f"{value:.{decimals}f}" == printed


def csv_values(path: Path) -> list[float]:
    """Every number in every cell of a CSV but its header row."""
    with path.open(newline="", encoding="utf-8") as handle:
        rows = list(csv.reader(handle))
    return [float(token) for row in rows[1:] for cell in row for token in NUMBER.findall(cell)]


def shown(path: Path) -> str:
    """`path` relative to the repository where it lies inside it."""
    return str(path.relative_to(ROOT)) if path.is_relative_to(ROOT) else str(path)


def quote_problems(page: Path) -> tuple[list[str], int]:
    """(problems, how many bold numbers were checked) for one page."""
    problems: list[str] = []
    checked = 0
    for block in blocks(page.read_text(encoding="utf-8")):
        quoted = [number for span in BOLD.findall(block) for number in NUMBER.findall(span)]
        if not quoted:
            continue
        sources = [
            (page.parent / target.split("#")[0]).resolve()
            for target in LINK.findall(block)
            if target.split("#")[0].endswith(".csv")
        ]
        where = " ".join(block.split())[:100]
        if not sources:
            problems.append(f"{page.name}: bold numbers {quoted} with no CSV linked beside them: {where}")
            continue
        values: list[float] = []
        for source in sources:
            if not source.is_file():
                problems.append(f"{page.name}: links {shown(source)}, which does not exist")
            else:
                values += csv_values(source)
        for number in quoted:
            checked += 1
            if not any(printed_matches(number, value) for value in values):
                names = ", ".join(shown(source) for source in sources)
                problems.append(f"{page.name}: {number} is in none of {names}: {where}")
    return problems, checked


@pytest.mark.parametrize("page", QUOTING_PAGES)
def test_every_quoted_number_is_in_the_csv_it_links(page: str) -> None:
    problems, _ = quote_problems(ROOT / page)
    assert not problems, "\n".join(problems)


def test_the_readme_quotes_its_numbers_with_their_sources() -> None:
    """The check above would pass on a README that quotes nothing checkably; this one would not."""
    _, checked = quote_problems(ROOT / "README.md")
    assert checked >= 20, f"README.md has only {checked} bold numbers linked to their CSVs"


def test_a_wrong_number_is_caught(tmp_path: Path) -> None:
    (tmp_path / "t.csv").write_text("task,score\nAnt-4x2,466.03\nWalker2d-6x1,0.5\n", encoding="utf-8")
    page = tmp_path / "page.md"
    page.write_text("- Ant ends at **466**, Walker at **0.50** ([t.csv](t.csv)).\n", encoding="utf-8")
    assert quote_problems(page) == ([], 2)
    page.write_text("- Ant ends at **467**, Walker at **0.50** ([t.csv](t.csv)).\n", encoding="utf-8")
    problems, _ = quote_problems(page)
    assert len(problems) == 1 and "467" in problems[0], problems
    page.write_text("- Ant ends at **466**, with no source.\n", encoding="utf-8")
    assert len(quote_problems(page)[0]) == 1
    page.write_text("- Ant ends at **466** ([t.csv](missing.csv)).\n", encoding="utf-8")
    assert any("does not exist" in p for p in quote_problems(page)[0])


@pytest.mark.parametrize(
    ("printed", "value", "expected"),
    [
        ("466", 466.03, True),
        ("0.202", 0.20198543698911, True),
        ("0.50", 0.5, True),
        ("1.00", 1.0, True),
        ("7.5e-10", 7.502281555341673e-10, True),
        ("6.9e-11", 6.864188647681722e-11, True),
        ("-6.0e6", -6000730.23, True),
        ("467", 466.03, False),
        ("0.20", 0.2019, True),
        ("0.21", 0.2019, False),
    ],
)
def test_numbers_match_as_printed(printed: str, value: float, expected: bool) -> None:
    assert printed_matches(printed, value) is expected


def test_readme_links_point_to_files_of_the_repository() -> None:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    missing = [
        target
        for target in LINK.findall(text)
        if "://" not in target and not target.startswith("#") and not (ROOT / target.split("#")[0]).exists()
    ]
    assert not missing, f"README.md links to paths that do not exist: {missing}"


def test_readme_set_up_commands_are_makefile_targets() -> None:
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    makefile = (ROOT / "Makefile").read_text(encoding="utf-8")
    for target in ("run", "test"):
        assert re.search(rf"^make {target}\b", readme, re.M), f"README.md lost `make {target}`"
        assert re.search(rf"^{target}:", makefile, re.M), f"Makefile lost its {target} target"


def test_the_cli_reference_names_every_command_and_option() -> None:
    import typer.main

    from harness.cli import app

    page = (ROOT / "docs" / "reference" / "cli.md").read_text(encoding="utf-8")
    missing: list[str] = []

    def walk(command: object, words: list[str]) -> None:
        if f"## `{' '.join(['madpo', *words])}`" not in page:
            missing.append(" ".join(["madpo", *words]))
        for param in getattr(command, "params", []):
            for option in [*getattr(param, "opts", []), *getattr(param, "secondary_opts", [])]:
                if option.startswith("-") and not re.search(rf"(?<![\w-]){re.escape(option)}(?![\w-])", page):
                    missing.append(f"madpo {' '.join(words)} {option}")
        for name, sub in getattr(command, "commands", {}).items():
            walk(sub, [*words, name])

    walk(typer.main.get_command(app), [])
    assert not missing, f"docs/reference/cli.md lacks {missing}: run scripts/cli_reference.py"
