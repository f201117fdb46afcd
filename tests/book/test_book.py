"""The book skeleton: book.toml validation, profiles, the nbclient runner, the artifact store."""

from __future__ import annotations

import json
import os
import re
import subprocess
import sys
import textwrap
from pathlib import Path

import nbformat
import pytest

from clsafe import book
from clsafe.artifacts import ArtifactStore, atomic_write_bytes, config_hash

ROOT = Path(__file__).resolve().parents[2]


# ---------------------------------------------------------------------------- helpers
def _nb(*sources: str) -> nbformat.NotebookNode:
    nb = nbformat.v4.new_notebook()
    nb.cells = [nbformat.v4.new_markdown_cell("# A tiny chapter\n\nWith an equation, $x^2$.")] + [nbformat.v4.new_code_cell(s) for s in sources]
    nb.metadata["kernelspec"] = {"name": "python3", "display_name": "Python 3", "language": "python"}
    return nb


def _toml(chapters: list[tuple[str, float]], profiles: dict[str, dict], defaults: dict | None = None) -> str:
    ch = ",\n".join(f'  {{ file = "{f}", timeout = {t} }}' for f, t in chapters)
    out = f'[book]\ntitle = "Tiny"\nauthors = ["t"]\ndescription = "d"\nsrc = "notebooks"\n\n[clsafe]\nchapters = [\n{ch}\n]\n'
    out += "\n[clsafe.defaults]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in (defaults or {}).items())
    for name, knobs in profiles.items():
        out += f"\n[clsafe.profiles.{name}]\n" + "".join(f"{k} = {json.dumps(v)}\n" for k, v in knobs.items())
    return out


@pytest.fixture
def tiny_book(tmp_path, monkeypatch):
    """A throw-away book with one passing, one failing and one slow chapter."""
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    nbformat.write(_nb("import os\nprint('profile', os.environ['CLSAFE_PROFILE'])\nopen('cwd.txt','w').write(os.getcwd())"), nbdir / "00_ok.ipynb")
    nbformat.write(_nb("x = 1", "raise ValueError('boom in cell two')", "y = 2"), nbdir / "01_fail.ipynb")
    nbformat.write(_nb("import time\ntime.sleep(60)"), nbdir / "02_slow.ipynb")
    profiles = {"smoke": {"description": "s", "steps": 1}, "standard": {"description": "st"}}
    defaults = {"steps": 10, "rate": 0.5}
    (tmp_path / "book.toml").write_text(_toml([("00_ok.ipynb", 60), ("01_fail.ipynb", 60), ("02_slow.ipynb", 3)], profiles,
                                              defaults))
    for var in (book.PROFILE_ENV, book.ROOT_ENV, book.BUILD_ENV, "PYTHONPATH"):
        monkeypatch.setenv(var, os.environ.get(var, ""))
    monkeypatch.delenv(book.PROFILE_ENV)
    return tmp_path


# ---------------------------------------------------------------------------- the real book.toml
def test_real_book_toml_is_valid_and_profiles_share_knobs():
    b = book.load_book(ROOT / "book.toml")
    assert {"smoke", "standard", "paper"} <= set(b.profiles)
    knobs = {name: set(p) for name, p in b.profiles.items()}
    assert len({frozenset(k) for k in knobs.values()}) == 1
    assert b.chapters[0].file == "00_introduction.ipynb" and b.chapters[-1].file == "07_results.ipynb"
    paper = b.profiles["paper"]
    assert paper["total_timesteps"] == 10_000_000 and paper["test_episodes"] == 500
    assert len(paper["envs"]) == 3 and len(paper["seeds"]) == 3
    # a profile holds only its overrides; the rest comes from [clsafe.defaults]
    import tomllib

    raw = tomllib.loads((ROOT / "book.toml").read_text())["clsafe"]
    for name, overrides in raw["profiles"].items():
        same = sorted(k for k, v in overrides.items() if raw["defaults"].get(k) == v)
        assert not same, f"profile {name!r} repeats the defaults of {same}; drop them from its table"
    assert b.profiles["smoke"]["cost_limit"] == raw["defaults"]["cost_limit"]
    assert b.profiles["smoke"]["total_timesteps"] == raw["profiles"]["smoke"]["total_timesteps"]


def test_profiles_merge_defaults_with_their_overrides(tiny_book):
    b = book.load_book(tiny_book)
    assert dict(b.profiles["smoke"]) == {"steps": 1, "rate": 0.5, "description": "s"}
    assert dict(b.profiles["standard"]) == {"steps": 10, "rate": 0.5, "description": "st"}
    assert b.profiles["standard"].steps == 10


def test_profile_reads_env_variable(monkeypatch):
    monkeypatch.setenv(book.PROFILE_ENV, "smoke")
    assert book.profile().name == "smoke"
    monkeypatch.delenv(book.PROFILE_ENV)
    assert book.profile().name == "standard"
    assert book.profile("paper").name == "paper"
    p = book.profile("smoke")
    assert p.seeds == p["seeds"]
    with pytest.raises(KeyError, match="no knob 'nope'"):
        p["nope"]


def test_unknown_profile_is_a_clear_error(monkeypatch):
    monkeypatch.setenv(book.PROFILE_ENV, "fast")
    with pytest.raises(book.BookError, match=r"unknown profile 'fast'.*defines \['paper', 'smoke', 'standard'\]"):
        book.profile()


# ---------------------------------------------------------------------------- validation
@pytest.mark.parametrize(
    "mutate, message",
    [
        (lambda t: t.replace('file = "00_ok.ipynb"', 'file = "07_missing.ipynb"'), r"chapter '07_missing.ipynb' is listed .* does not exist"),
        (lambda t: t.replace("steps = 1\n", "stpes = 1\n"), r"profile 'smoke' sets unknown knob\(s\) \['stpes'\]; define them in \[clsafe.defaults\]"),
        (lambda t: t.replace('description = "st"\n', ""), r"profile 'standard' lacks knob\(s\) \['description'\]; set them in \[clsafe.profiles.standard\]"),
        (lambda t: t.replace("steps = 1\n", 'steps = "one"\n'), r"profile 'smoke' sets steps = 'one', a str, but \[clsafe.defaults\] has a int"),
        (lambda t: t.replace("[clsafe.defaults]", "[clsafe.default]"), r"\[clsafe\].defaults is missing"),
        (lambda t: t.replace("[book]", "[bok]"), r"\.book is missing"),
        (lambda t: t.replace("timeout = 60 }", "timeout = -1 }", 1), r"timeout must be a positive number"),
        (lambda t: t.replace("[clsafe.profiles.standard]", "[clsafe.profiles.other]"), r"default profile \[clsafe.profiles.standard\] is missing"),
        (lambda t: t + "\n[[[", r"not valid TOML"),
    ],
)
def test_book_toml_validation_errors(tiny_book, mutate, message):
    p = tiny_book / "book.toml"
    p.write_text(mutate(p.read_text()))
    with pytest.raises(book.BookError, match=message):
        book.load_book(p)


def test_select_chapters(tiny_book):
    b = book.load_book(tiny_book)
    assert [c.file for c in b.select(["02", "00"])] == ["00_ok.ipynb", "02_slow.ipynb"]
    with pytest.raises(book.BookError, match="unknown chapters"):
        b.select(["09"])


# ---------------------------------------------------------------------------- the runner
def test_runner_executes_in_notebooks_dir_with_profile(tiny_book):
    b = book.load_book(tiny_book)
    out = tiny_book / "build"
    results = book.run_book("smoke", ["00"], out, book=b)
    assert results[0].ok
    executed = nbformat.read(out / "00_ok.ipynb", as_version=4)
    assert "profile smoke" in "".join(o.get("text", "") for o in executed.cells[1].outputs)
    assert Path((tiny_book / "notebooks" / "cwd.txt").read_text()).resolve() == (tiny_book / "notebooks").resolve()
    index = (out / "index.html").read_text()
    assert 'href="00_ok.html"' in index and (out / "00_ok.html").stat().st_size > 1000
    timings = json.loads((out / "timings.json").read_text())
    assert timings["profile"] == "smoke" and timings["chapters"]["00_ok.ipynb"]["ok"] is True
    html_page = (out / "00_ok.html").read_text()
    assert not re.search(r'<script[^>]+src="https?://', html_page)  # readable offline: no remote scripts
    assert 'src="_static/mathjax/MathJax.js' in html_page
    assert (out / "_static" / "mathjax" / "MathJax.js").is_file()


def test_runner_fails_names_cell_and_still_writes_notebook(tiny_book):
    import io

    b = book.load_book(tiny_book)
    out = tiny_book / "build"
    nbformat.write(_nb("print('not a chapter')"), tiny_book / "notebooks" / "99_draft.ipynb")
    lines = io.StringIO()
    with pytest.raises(book.ChapterFailed) as err:
        book.run_book("smoke", ["00", "01"], out, book=b, stream=lines)
    msg = str(err.value)
    assert "01_fail.ipynb" in msg and "cell 2" in msg and "boom in cell two" in msg
    executed = nbformat.read(out / "01_fail.ipynb", as_version=4)
    assert any(o.get("ename") == "ValueError" for o in executed.cells[2].outputs)
    # the failed chapter still gets its page, the failing cell and its traceback shown, and says it failed
    page = (out / "01_fail.html").read_text()
    assert "This chapter failed to execute in cell 2" in page and "boom in cell two" in page
    assert "FAILED" in (out / "index.html").read_text()
    printed = lines.getvalue()
    assert "[site] 01_fail.ipynb failed to execute" in printed
    # the notebook book.toml does not list is named in one line, and has no page
    assert [ln for ln in printed.splitlines() if "99_draft.ipynb" in ln] == [
        "[site] notebooks/99_draft.ipynb is not in book.toml's chapter list: it is not in the site"]
    assert not (out / "99_draft.html").exists()
    # a chapter never executed is shown as its source, marked so, not left out of the sidebar
    assert "Not executed in this build" in (out / "02_slow.html").read_text()


def test_site_marks_a_chapter_whose_source_changed_as_stale(tiny_book):
    from clsafe.book.pages import build_site

    b = book.load_book(tiny_book)
    out = tiny_book / "build"
    book.run_book("smoke", ["00"], out, book=b, site=False)
    src = tiny_book / "notebooks" / "00_ok.ipynb"
    nb = nbformat.read(src, as_version=4)
    nb.cells[1].source += "\nprint('changed')"
    nbformat.write(nb, src)
    report = build_site(b, b.profile("smoke"), out)
    assert report.stale == ["00_ok.ipynb"] and report.failed == []
    page = (out / "00_ok.html").read_text()
    assert "Stale: this chapter" in page and "profile smoke" in (out / "00_ok.ipynb").read_text()


def test_runner_enforces_chapter_timeout(tiny_book):
    b = book.load_book(tiny_book)
    with pytest.raises(book.ChapterFailed, match=r"02_slow.ipynb exceeded its 3 s limit"):
        book.run_book("smoke", ["02"], tiny_book / "build", book=b, site=False)


def test_cli_exit_status_and_profile_flag(tiny_book):
    env = dict(os.environ, CLSAFE_ROOT=str(tiny_book), PYTHONPATH=str(ROOT))
    env.pop(book.PROFILE_ENV, None)
    ok = subprocess.run([sys.executable, "-m", "clsafe.book", "run", "--profile", "standard", "--chapters", "00"],
                        env=env, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert "00_ok.ipynb ok" in ok.stdout
    executed = nbformat.read(tiny_book / "build" / "standard" / "00_ok.ipynb", as_version=4)
    assert "profile standard" in executed.cells[1].outputs[0]["text"]
    bad = subprocess.run([sys.executable, "-m", "clsafe.book", "run", "--profile", "smoke", "--chapters", "01"],
                         env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1
    assert "01_fail.ipynb failed in cell 2" in bad.stderr
    unknown = subprocess.run([sys.executable, "-m", "clsafe.book", "run", "--profile", "nope"], env=env,
                             capture_output=True, text=True, timeout=60)
    assert unknown.returncode == 1 and "unknown profile 'nope'" in unknown.stderr


def test_cli_load_only_builds_nothing(tmp_path):
    """``run --load-only``: a chapter that asks the store for a missing artifact fails naming it, and nothing is
    built; without the flag the same chapter builds it; the flag with ``--grid-only`` is refused."""
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    nbformat.write(_nb("from clsafe import book, config\n"
                       "def build(out):\n    (out / 'x.txt').write_text('built')\n"
                       "print(config.store(book.profile()).get_or_build('probe', {'n': 1}, build))"),
                   nbdir / "00_store.ipynb")
    (tmp_path / "book.toml").write_text(_toml([("00_store.ipynb", 60)], {"smoke": {"description": "s"},
                                                                       "standard": {"description": "st"}}))
    env = dict(os.environ, CLSAFE_ROOT=str(tmp_path), PYTHONPATH=str(ROOT), CLSAFE_ARTIFACTS_DIR=str(tmp_path / "a"))
    env.pop(book.PROFILE_ENV, None)
    env.pop("CLSAFE_LOAD_ONLY", None)
    run = [sys.executable, "-m", "clsafe.book", "run", "--profile", "smoke"]
    bad = subprocess.run(run + ["--load-only"], env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode == 1 and "00_store.ipynb failed" in bad.stderr
    executed = nbformat.read(tmp_path / "build" / "smoke" / "00_store.ipynb", as_version=4)
    shown = json.dumps([c.get("outputs", []) for c in executed.cells])
    assert "ArtifactMissing" in shown and "probe" in shown
    assert not list((tmp_path / "a").rglob("x.txt"))
    ok = subprocess.run(run, env=env, capture_output=True, text=True, timeout=120)
    assert ok.returncode == 0, ok.stderr
    assert len(list((tmp_path / "a").rglob("x.txt"))) == 1
    again = subprocess.run(run + ["--load-only"], env=env, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0, again.stderr  # now it is there: loading only is enough
    both = subprocess.run(run + ["--load-only", "--grid-only", "--executor", "local"], env=env, capture_output=True,
                          text=True, timeout=60)
    assert both.returncode == 1 and "--load-only" in both.stderr


def test_a_missing_knob_is_one_line_from_the_command(tmp_path):
    """A profile without a knob the grid reads (a book.toml whose defaults lack ``envs``): ``run --executor``
    ends with one line naming the knob and the fix, no traceback; in code it is a BookError and a KeyError."""
    nbdir = tmp_path / "notebooks"
    nbdir.mkdir()
    nbformat.write(_nb("print(1)"), nbdir / "00_one.ipynb")
    (tmp_path / "book.toml").write_text(_toml([("00_one.ipynb", 60)], {"smoke": {"description": "s"},
                                                                     "standard": {"description": "st"}}))
    env = dict(os.environ, CLSAFE_ROOT=str(tmp_path), PYTHONPATH=str(ROOT), CLSAFE_ARTIFACTS_DIR=str(tmp_path / "a"))
    env.pop(book.PROFILE_ENV, None)
    run = [sys.executable, "-m", "clsafe.book", "run", "--profile", "smoke", "--executor", "local", "--grid-only"]
    out = subprocess.run(run, env=env, capture_output=True, text=True, timeout=120)
    assert out.returncode == 1, out.stderr
    assert "Traceback" not in out.stderr and "has no knob 'envs'" in out.stderr, out.stderr
    assert len(out.stderr.strip().splitlines()) == 1, out.stderr
    from clsafe.config import MissingKnob, Profile

    p = Profile("tiny", {"seeds": [0]})
    with pytest.raises(MissingKnob, match="has no knob 'envs'; add it") as e:
        p["envs"]
    assert isinstance(e.value, KeyError) and isinstance(e.value, book.BookError)
    assert p.get("envs") is None and "envs" not in p and p.get("seeds") == [0]


# ---------------------------------------------------------------------------- the artifact store
def test_store_hit_miss_and_atomicity(tmp_path, capsys):
    store = ArtifactStore(tmp_path)
    calls = []

    def build(out: Path):
        calls.append(1)
        (out / "data.txt").write_text("hello")

    cfg = {"env": "PointGoal1", "seed": 0, "steps": [1, 2]}
    p1 = store.get_or_build("agent", cfg, build)
    p2 = store.get_or_build("agent", dict(reversed(list(cfg.items()))), build)  # key order does not matter
    assert p1 == p2 and len(calls) == 1 and (p1 / "data.txt").read_text() == "hello"
    meta = json.loads((p1 / "meta.json").read_text())
    assert meta["config_hash"] == config_hash(cfg) and meta["versions"]["clsafe"]
    p3 = store.get_or_build("agent", dict(cfg, seed=1), build)
    assert p3 != p1 and len(calls) == 2

    def crash(out: Path):
        (out / "half.txt").write_text("partial")
        raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        store.get_or_build("agent", dict(cfg, seed=2), crash)
    assert not store.path("agent", dict(cfg, seed=2)).exists()
    assert store.meta("agent", dict(cfg, seed=2)) is None
    p4 = store.get_or_build("agent", dict(cfg, seed=2), build)
    assert (p4 / "data.txt").exists() and not (p4 / "half.txt").exists()


def test_store_rebuilds_stale_versions_with_a_message(tmp_path, capsys):
    store = ArtifactStore(tmp_path)
    cfg = {"a": 1}
    p = store.get_or_build("formula", cfg, lambda out: (out / "f.txt").write_text("1"))
    meta = json.loads((p / "meta.json").read_text())
    meta["versions"]["clsafe"] = "0.0.0-old"
    (p / "meta.json").write_text(json.dumps(meta))
    capsys.readouterr()
    store.get_or_build("formula", cfg, lambda out: (out / "f.txt").write_text("2"))
    out = capsys.readouterr().out
    assert "rebuild formula/" in out and "clsafe 0.0.0-old ->" in out
    assert (p / "f.txt").read_text() == "2"


def test_store_json_and_dir_without_meta_is_not_loaded(tmp_path):
    store = ArtifactStore(tmp_path, verbose=False)
    n = []
    assert store.json("metrics", {"k": 1}, lambda: n.append(1) or {"f1": 0.9}) == {"f1": 0.9}
    assert store.json("metrics", {"k": 1}, lambda: n.append(1) or {"f1": 0.0}) == {"f1": 0.9}
    assert len(n) == 1
    fake = store.path("metrics", {"k": 2})
    fake.mkdir(parents=True)
    (fake / "result.json").write_text('{"f1": -1}')  # no meta.json: an interrupted, non-atomic write
    assert store.json("metrics", {"k": 2}, lambda: {"f1": 0.5}) == {"f1": 0.5}


def test_atomic_write_leaves_old_file_on_failure(tmp_path, monkeypatch):
    target = tmp_path / "x.bin"
    atomic_write_bytes(target, b"old")

    def boom(*a, **k):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", boom)
    with pytest.raises(OSError):
        atomic_write_bytes(target, b"new")
    assert target.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["x.bin"]


# ---------------------------------------------------------------------------- hygiene
def test_notebooks_are_committed_without_outputs():
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        nb = nbformat.read(path, as_version=4)
        for i, cell in enumerate(nb.cells):
            if cell.cell_type == "code":
                assert not cell.outputs, f"{path.name} cell {i} has outputs; strip them before committing"
                assert cell.execution_count is None, f"{path.name} cell {i} has an execution count"


def test_every_notebook_cell_has_a_unique_id():
    """nbformat 4.5 cells need ids (a missing one is only a warning today, an error in future nbformat)."""
    for path in sorted((ROOT / "notebooks").glob("*.ipynb")):
        raw = json.loads(path.read_text())
        ids = [c.get("id") for c in raw["cells"]]
        assert all(ids), f"{path.name}: cells {[i for i, x in enumerate(ids) if not x]} have no id"
        assert len(set(ids)) == len(ids), f"{path.name}: duplicate cell ids"


def test_every_notebook_is_listed_in_book_toml():
    b = book.load_book(ROOT / "book.toml")
    listed = {c.file for c in b.chapters}
    on_disk = {p.name for p in (ROOT / "notebooks").glob("*.ipynb")}
    assert on_disk == listed, f"unlisted: {sorted(on_disk - listed)}"


def test_importing_support_does_not_import_torch():
    code = textwrap.dedent("""
        import sys, clsafe, clsafe.book, clsafe.artifacts
        import clsafe.support  # must import (a broken import fails the test) ...
        clsafe.support.Formula  # ... down to its public names
        assert 'torch' not in sys.modules, 'torch was imported'
    """)
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120, env=dict(os.environ, PYTHONPATH=str(ROOT)))
