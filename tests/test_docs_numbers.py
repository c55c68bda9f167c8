"""``tools/docs_numbers.py``: every figure the README and docs/ mark is its JSON's, and the
path and format language on hand-made inputs (docs/numbers.md). Pure Python, no JAX."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "tools"))

import docs_numbers as dn  # noqa: E402

DATA = {
    "rows": [{"E": 64, "algo": "ddqn", "steps_per_s": 637327.4, "ratio": 1.4295},
             {"E": 1024, "algo": "ddqn", "steps_per_s": 895383.9, "ratio": 1.3424},
             {"E": 1024, "algo": "apaa", "steps_per_s": 442613.2, "ratio": 0.5}],
    "baselines": {"1024": {"steps": 100}, "learned-search": 0.9276, "APAA, plain": -0.05},
    "ci": [745.3, 877.6],
    "wall_s": 1286.06,
    "count": 10.0,
    "name": "fc-v1607",
}


@pytest.fixture
def root(tmp_path):
    (tmp_path / "r").mkdir()
    (tmp_path / "r" / "a.json").write_text(json.dumps(DATA))
    (tmp_path / "r" / "b.json").write_text(json.dumps({"x": 4.0}))
    return tmp_path


def value(expr, root, file="r/a.json"):
    return dn.evaluate(expr, dn.Loader(root), file)


def test_paths_walk_keys_indices_and_rows_chosen_by_their_fields(root):
    assert value("wall_s", root) == 1286.06
    assert value("rows[0].E", root) == 64
    assert value("rows[-1].algo", root) == "apaa"
    assert value("rows[E=1024,algo=ddqn].steps_per_s", root) == 895383.9
    assert value('rows[algo="apaa"].E', root) == 1024
    assert value('baselines["learned-search"]', root) == 0.9276
    assert value('baselines["APAA, plain"]', root) == -0.05
    assert value("baselines[1024].steps", root) == 100       # an integer on a dict is a key
    assert value("rows[*].E", root) == [64, 1024, 1024]
    assert value("rows[?E=1024].algo", root) == ["ddqn", "apaa"]
    assert value("ci", root) == [745.3, 877.6]
    assert value('baselines["learned-search","APAA, plain"]', root) == [0.9276, -0.05]
    assert value("rows[0][E,algo]", root) == [64, "ddqn"]
    assert value("[rows]", root) == DATA["rows"]
    assert value("{r/b.json}x", root) == 4.0                    # another file


def test_expressions_combine_paths_numbers_and_functions(root):
    assert value("rows[1].steps_per_s/rows[0].steps_per_s", root) == pytest.approx(
        895383.9 / 637327.4)
    assert value("wall_s/60", root) == pytest.approx(21.434333)
    assert value("2*(wall_s-1286)+1", root) == pytest.approx(1.12)
    assert value("-ci[0]", root) == -745.3
    assert value("max(rows[*].ratio)", root) == 1.4295
    assert value("min(rows[?E=1024].ratio)", root) == 0.5
    assert value("mean(ci)", root) == pytest.approx(811.45)
    assert value("len(rows)", root) == 3
    assert value("abs(baselines[\"APAA, plain\"])", root) == 0.05
    assert value("max(ci[0],{r/b.json}x)", root) == 745.3
    assert value("wall_s/{r/b.json}x", root) == pytest.approx(321.515)
    assert value("rows[*].E/64", root) == [1, 16, 16]             # a list and a number
    assert value("max(100-ci)", root) == pytest.approx(-645.3)
    assert value("list(ci,wall_s,rows[?E=64].E)", root) == [745.3, 877.6, 1286.06, 64]
    assert value("median(rows[*].E)", root) == 1024
    assert value("rows[?ratio].E", root) == [64, 1024, 1024]
    assert value("[rows,ci][?E].algo", root) == ["ddqn", "ddqn", "apaa"]
    assert value("count(rows[*].E,1024)", root) == 2


@pytest.mark.parametrize("v, fmt, text", [
    (895383.9, ",.0f", "895,384"),
    (1.4295, ".2f", "1.43"),
    (10.0, "d", "10"),
    (10, "", "10"),
    ("fc-v1607", "", "fc-v1607"),
    (1409876.0, "M:.2f", "1.41 M"),
    (4130.0, "k:.1f", "4.1 k"),
    (1.4295, "x:.2f", "1.43x"),
    (0.905, "pct:.0f", "90 %"),      # 90.5: Python rounds half to even
    (0.1234, ".1%", "12.3%"),
    ([0.94, 0.872, 0.911], "range:.2f", "0.87-0.94"),
    ([745.3, 877.6], "ci:.0f", "[745, 878]"),
    ({"mean": 811.4, "sd": 93.0, "lo": 744.85, "hi": 877.95}, "ci:.0f", "[745, 878]"),
    ({"mean": 811.4, "sd": 93.0, "lo": 744.85, "hi": 877.95}, "pm:.1f", "811.4 ± 93.0"),
    ({"mean": 47.66, "sd": 21.2, "lo": 46.34, "hi": 48.97}, "mci:.1f", "47.7 [46.3, 49.0]"),
])
def test_formats(v, fmt, text):
    assert dn.render(v, fmt) == text


@pytest.mark.parametrize("expr, fmt, message", [
    ("nope", "", "no key 'nope' at the root (keys: 'rows'"),
    ("rows[E=1024].steps_per_s", ",.0f", "[E=1024] matches 2 elements at rows, not one"),
    ("rows[E=7].E", "", "[E=7] matches 0 elements"),
    ("rows[5]", "", "index 5 out of range at rows (3 elements)"),
    ("wall_s.x", "", "wall_s is a float, not a dict"),
    ("wall_s", "", "the float 1286.06 needs a format"),
    ("wall_s", "d", "1286.06 is not a whole number"),
    ("wall_s", "q", "format 'q' of 1286.06"),
    ("ci", ".1f", "a list (2 elements) needs the range or ci format"),
    ("rows", ".1f", "a list (3 elements)"),
    ("wall_s/0", ".1f", "division by zero"),
    ("name/2", ".1f", "'fc-v1607' is not a number"),
    ("rows[*].E/ci", ".1f", "two lists in one operation"),
    ("ci", "pm:.1f", "is not a dict with mean, sd"),
    ("count(ci)", "", "count takes a list and a value"),
    ("rows[", "", "expected more but found the end"),
    ("{r/none.json}x", "", "r/none.json: no such file"),
])
def test_errors_name_the_problem(root, expr, fmt, message):
    with pytest.raises(dn.PathError, match=None) as e:
        dn.render(value(expr, root), fmt)
    assert message in str(e.value)


def doc(root, text, name="doc.md"):
    (root / name).write_text(text)
    return name


def test_check_passes_agreeing_figures_and_catches_a_wrong_one(root):
    good = doc(root, "At E = 1024, <!-- num r/a.json rows[E=1024,algo=ddqn].steps_per_s ,.0f "
                     "-->895,384<!-- /num --> steps/s; <!-- num r/a.json rows[0].ratio x:.2f -->"
                     "1.43x<!-- /num --> faster.\n", "good.md")
    assert dn.check(root, [good]) == ([], [], 2)
    wrong = doc(root, "line one\n| 1024 | <!-- num r/a.json rows[E=1024,algo=ddqn].steps_per_s "
                      "M:.2f -->1.41 M<!-- /num --> |\n", "wrong.md")
    bad, errors, count = dn.check(root, [good, wrong])
    assert errors == [] and count == 3
    assert bad == ["wrong.md:2: r/a.json rows[E=1024,algo=ddqn].steps_per_s M:.2f: "
                   "the JSON gives '0.90 M', the text says '1.41 M'"]
    assert dn.main(["--root", str(root), "--check", wrong]) == 1


def test_write_re_renders_only_the_marked_texts(root):
    text = ("Two <!-- num r/a.json rows[0].E -->65<!-- /num --> and "
            "<!-- num r/a.json count d -->9<!-- /num -->, untouched 65.\n"
            "```\n<!-- num r/a.json rows[0].E -->example<!-- /num -->\n```\n"
            "Inline `<!-- num r/a.json rows[0].E -->example<!-- /num -->` too.\n")
    name = doc(root, text)
    assert dn.main(["--root", str(root), "--write", name]) == 0
    assert (root / name).read_text() == text.replace("-->65<", "-->64<").replace(
        "-->9<", "-->10<")
    assert dn.check(root, [name]) == ([], [], 2)    # code is an example, not a figure


def test_malformed_and_unresolvable_markers_name_file_and_line(root, capsys):
    name = doc(root, "ok\nhalf <!-- num r/a.json wall_s .1f -->1286.1 and no close\n")
    bad, errors, _ = dn.check(root, [name])
    assert bad == [] and errors == [f"{name}:2: a '<!-- num ... -->' without its "
                                    "'<!-- /num -->' on the same line (or the other way round)"]
    name = doc(root, "a\nb\n<!-- num r/a.json rows[9].E -->1<!-- /num -->\n"
                     "<!-- num r/none.json x -->1<!-- /num -->\n<!-- num r/a.json -->1<!-- /num -->\n")
    bad, errors, _ = dn.check(root, [name])
    assert errors[0] == f"{name}:5: a marker needs 'FILE.json EXPRESSION [FORMAT]', found 'r/a.json'"
    name = doc(root, "a\nb\n<!-- num r/a.json rows[9].E -->1<!-- /num -->\n"
                     "<!-- num r/none.json x -->1<!-- /num -->\n")
    bad, errors, _ = dn.check(root, [name])
    assert errors == [f"{name}:3: r/a.json rows[9].E: index 9 out of range at rows (3 elements)",
                      f"{name}:4: r/none.json x: r/none.json: no such file"]
    assert dn.main(["--root", str(root), "--write", name]) == 2
    assert "index 9 out of range" in capsys.readouterr().err
    assert (root / name).read_text().count("-->1<") == 2      # nothing written


def test_generated_blocks_are_checked_against_their_renderer(root, monkeypatch):
    (root / "render.py").write_text("def table(d):\n    return f\"| {d['x']:.1f} |\"\n")
    monkeypatch.setitem(dn.BLOCKS, "t", ("render.py", "table", "r/b.json"))
    name = doc(root, "x\n<!-- t:begin -->\n| 3.0 |\n<!-- t:end -->\n")
    bad, errors, _ = dn.check(root, [name])
    assert errors == [] and bad == [f"{name}:3: block t (r/b.json through render.py): the JSON "
                                    "gives '| 4.0 |', the text says '| 3.0 |'"]
    assert dn.main(["--root", str(root), "--write", name]) == 0
    assert (root / name).read_text() == "x\n<!-- t:begin -->\n| 4.0 |\n<!-- t:end -->\n"


def test_find_names_the_path_and_format_of_a_quoted_figure(root, capsys):
    assert dn.find(DATA, "895,384") == [("rows[E=1024,algo=ddqn].steps_per_s", ",.0f")]
    assert ("rows[algo=apaa].steps_per_s", "M:.2f") in dn.find(DATA, "0.44 M")
    assert dn.main(["--root", str(root), "--find", "r/a.json", "1.43x"]) == 0
    assert "r/a.json rows[E=64].ratio x:.2f -->1.43x<" in capsys.readouterr().out


def test_every_marked_figure_of_the_readme_and_docs_is_its_json():
    bad, errors, count = dn.check()
    assert errors == []
    assert bad == [], "\n".join(["figures that differ from their JSON; if the JSON is the new "
                                 "measurement, python tools/docs_numbers.py --write re-renders "
                                 "them (docs/numbers.md):"] + bad)
    assert count >= 1500, f"only {count} marked figures: did the marker syntax change?"
