"""Bad input, command by command: every case ends with exit code 2 (1 for work that failed), one line
on stderr that says what is wrong (no traceback), and nothing written or changed in the folder.

Each case runs the real command line in a fresh folder holding a few good and bad files; the folder's
listing and every file's content are compared before and after (hidden temporary files count).
"""

from __future__ import annotations

import hashlib
import json
import os
import pathlib
import sqlite3
import subprocess
import sys

import pytest

import loopsieve as ls

GOOD_2D = "csail"  # small, fast, has loop closures


def _files(d: pathlib.Path) -> dict[str, str]:
    out = {}
    for p in sorted(d.rglob("*")):
        key = str(p.relative_to(d))
        if p.is_symlink():
            out[key] = "link:" + os.readlink(p)
        elif p.is_dir():
            out[key] = "dir"
        else:
            out[key] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


@pytest.fixture(scope="module")
def template(tmp_path_factory) -> pathlib.Path:
    """Files every case may use (copied into each case's own folder)."""
    d = tmp_path_factory.mktemp("bad-input-template")
    g = ls.read(GOOD_2D)
    g.write(d / "g.g2o")
    text = (d / "g.g2o").read_text()
    lines = text.splitlines(keepends=True)
    first_edge = next(i for i, ln in enumerate(lines) if ln.startswith("EDGE"))
    ls.read("smallgrid3d").write(d / "g3.g2o")
    (d / "unknown_tag.g2o").write_text(text + "FOO_BAR 1 2 3\n")
    short = lines[first_edge].split()[:-2]
    (d / "short_record.g2o").write_text("".join(lines[:first_edge]) + " ".join(short) + "\n")
    word = lines[first_edge].split()
    word[3] = "one"
    (d / "word.g2o").write_text("".join(lines[:first_edge]) + " ".join(word) + "\n")
    nan = lines[first_edge].split()
    nan[3] = "nan"
    (d / "nan.g2o").write_text("".join(lines[:first_edge]) + " ".join(nan) + "\n")
    neg = lines[first_edge].split()
    neg[6] = "-5"  # the first information entry
    (d / "not_pd.g2o").write_text("".join(lines[:first_edge]) + " ".join(neg) + "\n")
    (d / "missing_vertex.g2o").write_text(text + "EDGE_SE2 0 99999 1 0 0 1 0 0 1 0 1\n")
    (d / "duplicate_vertex.g2o").write_text(lines[0] + text)
    (d / "mixed_dim.g2o").write_text(text + "VERTEX_SE3:QUAT 99999 0 0 0 0 0 0 1\n")
    (d / "empty.g2o").write_text("")
    (d / "binary.g2o").write_bytes(bytes(range(256)) * 8)
    (d / "huge_token.g2o").write_text("VERTEX_SE2 0 " + "1" * 2_000_000 + " 0 0\n")
    (d / "folder.g2o").mkdir()
    (d / "self_loop.g2o").write_text(text + "EDGE_SE2 3 3 1 0 0 1 0 0 1 0 1\n")
    (d / "latin1.json").write_bytes('{"a": "caf\u00e9"}'.encode("latin-1"))
    (d / "broken.json").write_text('{"format": "loopsieve-labels", ')
    (d / "list.json").write_text("[1, 2, 3]\n")
    (d / "bad.tum").write_text("0 0 0 0 0 0 0 1\n1 1 0 zero 0 0 0 1\n")
    (d / "short.times").write_text("0.5\n")
    (d / "other.labels.json").write_text("{}")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "loopsieve",
            "inject",
            str(d / "g.g2o"),
            "-o",
            str(d / "inj.g2o"),
            "--seed",
            "1",
        ],
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, r.stderr
    (d / "text_store.sqlite").write_text("this is not a database\n")
    con = sqlite3.connect(d / "foreign.sqlite")
    con.execute("CREATE TABLE music (title TEXT)")
    con.commit()
    con.close()
    (d / "truncated.sqlite").write_bytes(b"SQLite format 3\x00" + b"\x00" * 40)
    (d / "bad.toml").write_text("name = 'x'\ndatasets = [\n")
    (d / "unknown_key.toml").write_text("name = 'x'\ndatasets = ['csail']\nmethods = ['l2']\ncolour = 1\n")
    (d / "afile").write_text("keep me\n")
    (d / "exists.g2o").write_text("keep me\n")
    os.symlink(d / "nowhere.g2o", d / "dangling.g2o")
    os.link(d / "g.g2o", d / "hardlink.g2o")
    return d


# (id, argv with {d} for the case's folder, expected exit code, a part of the message)
CASES = [
    # usage
    ("unknown-command", ["nosuchcmd"], 2, "nosuchcmd"),
    ("unknown-option", ["optimize", "{d}/g.g2o", "--nosuch"], 2, "--nosuch"),
    ("missing-argument", ["optimize"], 2, "source"),
    ("not-an-integer", ["optimize", "{d}/g.g2o", "--max-iterations", "abc"], 2, "--max-iterations"),
    ("json-output-exists", ["info", "{d}/g.g2o", "--json", "{d}/afile"], 2, "--force"),
    # reading graphs
    ("missing-file", ["info", "{d}/nope.g2o"], 2, "no file or bundled dataset"),
    ("unknown-dataset", ["info", "nosuchdataset"], 2, "nosuchdataset"),
    ("unknown-tag", ["info", "{d}/unknown_tag.g2o"], 2, "FOO_BAR"),
    ("short-record", ["info", "{d}/short_record.g2o"], 2, "short_record.g2o:1046: expected 11 fields"),
    ("word-for-number", ["info", "{d}/word.g2o"], 2, "one"),
    ("nan-value", ["info", "{d}/nan.g2o"], 2, "nan.g2o:1046: field 3 (dx)"),
    ("information-not-pd", ["info", "{d}/not_pd.g2o"], 2, "positive"),
    ("edge-to-missing-vertex", ["info", "{d}/missing_vertex.g2o"], 2, "99999"),
    ("duplicate-vertex", ["info", "{d}/duplicate_vertex.g2o"], 2, "line"),
    ("mixed-dimensions", ["info", "{d}/mixed_dim.g2o"], 2, "line"),
    ("empty-file", ["info", "{d}/empty.g2o"], 2, "empty.g2o"),
    ("binary-file", ["info", "{d}/binary.g2o"], 2, "binary.g2o"),
    ("huge-token", ["info", "{d}/huge_token.g2o"], 2, "(2000000 characters)"),
    ("folder-as-graph", ["info", "{d}/folder.g2o"], 2, "folder.g2o"),
    ("self-loop", ["info", "{d}/self_loop.g2o"], 2, "self_loop.g2o:2218: self-loop"),
    # optimize: methods and parameters
    ("unknown-method", ["optimize", "{d}/g.g2o", "-m", "nosuch"], 2, "nosuch"),
    ("unknown-parameter", ["optimize", "{d}/g.g2o", "-m", "dcs", "-p", "colour=1"], 2, "colour"),
    ("parameter-out-of-range", ["optimize", "{d}/g.g2o", "-m", "dcs", "-p", "phi=-1"], 2, "phi"),
    ("parameter-not-a-number", ["optimize", "{d}/g.g2o", "-m", "dcs", "-p", "phi=lots"], 2, "phi"),
    ("parameter-without-value", ["optimize", "{d}/g.g2o", "-m", "dcs", "-p", "phi"], 2, "phi"),
    ("unknown-solver", ["optimize", "{d}/g.g2o", "--solver", "magic"], 2, "magic"),
    ("zero-iterations", ["optimize", "{d}/g.g2o", "--max-iterations", "-3"], 2, "max_iterations"),
    ("clusters-without-cps", ["optimize", "{d}/g.g2o", "--clusters", "{d}/c.txt"], 2, "--clusters"),
    ("truth-without-labels", ["optimize", "{d}/g.g2o", "--truth", "csail"], 2, "--truth"),
    # optimize: outputs
    ("output-folder-missing", ["optimize", "{d}/g.g2o", "-o", "{d}/no/x.g2o"], 2, "does not exist"),
    ("output-is-input", ["optimize", "{d}/g.g2o", "-o", "{d}/g.g2o", "--force"], 2, "input"),
    ("output-hard-link-to-input", ["optimize", "{d}/g.g2o", "-o", "{d}/hardlink.g2o", "--force"], 2, "input"),
    ("two-outputs-one-path", ["optimize", "{d}/g.g2o", "-o", "{d}/x", "--tum", "{d}/x"], 2, "same file"),
    ("output-exists", ["optimize", "{d}/g.g2o", "-o", "{d}/exists.g2o"], 2, "--force"),
    ("output-is-folder", ["optimize", "{d}/g.g2o", "-o", "{d}/folder.g2o", "--force"], 2, "folder"),
    ("output-dangling-link", ["optimize", "{d}/g.g2o", "-o", "{d}/dangling.g2o"], 2, "--force"),
    (
        "disk-full",
        ["optimize", "{d}/g.g2o", "-o", "{d}/ok.g2o", "--json", "/dev/full", "--force"],
        2,
        "space",
    ),
    # labels and truth
    ("labels-missing", ["optimize", "{d}/inj.g2o", "--labels", "{d}/nope.json"], 2, "not found"),
    ("labels-not-utf8", ["optimize", "{d}/inj.g2o", "--labels", "{d}/latin1.json"], 2, "latin1.json"),
    ("labels-broken-json", ["optimize", "{d}/inj.g2o", "--labels", "{d}/broken.json"], 2, "broken.json"),
    ("labels-not-an-object", ["optimize", "{d}/inj.g2o", "--labels", "{d}/list.json"], 2, "list.json"),
    ("labels-of-another-graph", ["optimize", "{d}/g.g2o", "--labels", "{d}/inj.labels.json"], 2, "labels"),
    ("labels-empty-object", ["evaluate", "{d}/inj.g2o", "--labels", "{d}/other.labels.json"], 2, "labels"),
    ("truth-missing", ["evaluate", "{d}/g.g2o", "--truth", "{d}/nope.tum"], 2, "nope.tum"),
    ("truth-bad-tum", ["evaluate", "{d}/g.g2o", "--truth", "{d}/bad.tum"], 2, "bad.tum"),
    (
        "unknown-truth-source",
        ["evaluate", "{d}/g.g2o", "--truth", "csail", "--truth-source", "magic"],
        2,
        "magic",
    ),
    ("verdicts-broken", ["evaluate", "{d}/g.g2o", "--verdicts", "{d}/broken.json"], 2, "broken.json"),
    ("verdicts-not-utf8", ["evaluate", "{d}/g.g2o", "--verdicts", "{d}/latin1.json"], 2, "latin1.json"),
    ("result-missing", ["evaluate", "{d}/nope.g2o", "--truth", "csail"], 2, "nope.g2o"),
    # convert, clean, inject
    ("convert-unknown-format", ["convert", "{d}/g.g2o", "{d}/x.pcd"], 2, ".pcd"),
    ("convert-to-itself", ["convert", "{d}/g.g2o", "{d}/g.g2o", "--force"], 2, "input"),
    # TUM times and their association
    (
        "timestamps-missing",
        ["convert", "{d}/g.g2o", "{d}/x.tum", "--timestamps", "{d}/nope.txt"],
        2,
        "nope.txt",
    ),
    (
        "timestamps-too-few",
        ["convert", "{d}/g.g2o", "{d}/x.tum", "--timestamps", "{d}/short.times"],
        2,
        "1 timestamps",
    ),
    ("rate-not-positive", ["convert", "{d}/g.g2o", "{d}/x.tum", "--rate", "0"], 2, "positive frequency"),
    ("rate-for-a-graph-output", ["convert", "{d}/g.g2o", "{d}/x.g2o", "--rate", "10"], 2, "TUM output"),
    (
        "rate-and-timestamps",
        ["convert", "{d}/g.g2o", "{d}/x.tum", "--rate", "1", "--timestamps", "{d}/short.times"],
        2,
        "not both",
    ),
    ("rate-without-tum", ["optimize", "{d}/g.g2o", "-o", "{d}/x.g2o", "--rate", "10"], 2, "--tum"),
    (
        "t-max-diff-negative",
        ["evaluate", "{d}/g.g2o", "--truth", "csail", "--t-max-diff", "-0.5"],
        2,
        "--t-max-diff",
    ),
    ("clean-output-folder-missing", ["clean", "{d}/g.g2o", "-o", "{d}/no/x.g2o"], 2, "does not exist"),
    (
        "inject-percent-too-high",
        ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--outliers", "150"],
        2,
        "percentage",
    ),
    ("inject-percent-not-number", ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--outliers", "abc"], 2, "abc"),
    ("inject-unknown-scheme", ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--scheme", "magic"], 2, "magic"),
    ("inject-negative-count", ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--count", "-4"], 2, "count"),
    ("inject-negative-seed", ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--seed", "-1"], 2, "seed"),
    ("inject-labels-exist", ["inject", "{d}/g.g2o", "-o", "{d}/inj.g2o"], 2, "--force"),
    (
        "inject-bad-information",
        ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--information", "a b"],
        2,
        "information",
    ),
    (
        "inject-quantile-not-a-probability",
        ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--scheme", "risam", "--quantile", "1.5"],
        2,
        "quantile must be a probability",
    ),
    (
        "inject-option-of-another-scheme",
        ["inject", "{d}/g.g2o", "-o", "{d}/x.g2o", "--scheme", "mixed", "--stretch-max", "10"],
        2,
        "stretch_max is an option of the scheme aliasing",
    ),
    (
        "inject-stretches-too-long",
        ["inject", "{d}/g3.g2o", "-o", "{d}/x.g2o", "--scheme", "aliasing", "--stretch-max", "80"],
        2,
        "two disjoint stretches",
    ),
    # generate
    ("generate-unknown-world", ["generate", "forest", "-o", "{d}/x.g2o"], 2, "forest"),
    ("generate-too-few-poses", ["generate", "grid", "--poses", "1", "-o", "{d}/x.g2o"], 2, "poses"),
    ("generate-bad-dimension", ["generate", "grid", "--dim", "4", "-o", "{d}/x.g2o"], 2, "dim"),
    ("generate-negative-noise", ["generate", "grid", "--sigma-xy", "-1", "-o", "{d}/x.g2o"], 2, "sigma_xy"),
    (
        "generate-truth-is-output",
        ["generate", "grid", "-o", "{d}/x.g2o", "--truth", "{d}/x.g2o"],
        2,
        "same file",
    ),
    # bench and its store
    (
        "bench-missing-dataset",
        ["bench", "--db", "{d}/r.sqlite", "-d", "{d}/nope.g2o", "-m", "l2"],
        2,
        "nope.g2o",
    ),
    (
        "bench-junk-dataset",
        ["bench", "--db", "{d}/r.sqlite", "-d", "{d}/word.g2o", "-m", "l2"],
        2,
        "word.g2o",
    ),
    ("bench-foreign-store", ["bench", "--db", "{d}/foreign.sqlite", "-d", "csail", "-m", "l2"], 2, "foreign"),
    ("bench-text-store", ["bench", "--db", "{d}/text_store.sqlite", "-d", "csail", "-m", "l2"], 2, "store"),
    (
        "bench-truncated-store",
        ["bench", "--db", "{d}/truncated.sqlite", "-d", "csail", "-m", "l2"],
        2,
        "store",
    ),
    ("bench-store-is-folder", ["bench", "--db", "{d}/folder.g2o", "-d", "csail", "-m", "l2"], 2, "folder"),
    (
        "bench-bad-seeds",
        ["bench", "--db", "{d}/r.sqlite", "-d", "csail", "-m", "l2", "--seeds", "a-b"],
        2,
        "seeds",
    ),
    ("bench-bad-toml", ["bench", "{d}/bad.toml", "--db", "{d}/r.sqlite"], 2, "bad.toml"),
    ("bench-unknown-key", ["bench", "{d}/unknown_key.toml", "--db", "{d}/r.sqlite"], 2, "colour"),
    ("bench-missing-experiment", ["bench", "{d}/nope.toml", "--db", "{d}/r.sqlite"], 2, "nope.toml"),
    ("bench-unknown-preset", ["bench", "--preset", "magic", "--db", "{d}/r.sqlite"], 2, "magic"),
    ("bench-zero-jobs", ["bench", "--db", "{d}/r.sqlite", "-d", "csail", "-m", "l2", "-j", "0"], 2, "jobs"),
    ("bench-unknown-method", ["bench", "--db", "{d}/r.sqlite", "-d", "csail", "-m", "nosuch"], 2, "nosuch"),
    (
        "bench-cache-is-file",
        ["bench", "--db", "{d}/r.sqlite", "-d", "csail", "-m", "l2", "--cache", "{d}/afile"],
        2,
        "afile",
    ),
    # report and plot
    ("report-missing-store", ["report", "{d}/nope.sqlite", "-o", "{d}/rep"], 2, "not found"),
    ("report-folder-store", ["report", "{d}/folder.g2o", "-o", "{d}/rep"], 2, "folder"),
    ("report-foreign-store", ["report", "{d}/foreign.sqlite", "-o", "{d}/rep"], 2, "foreign"),
    ("report-text-store", ["report", "{d}/text_store.sqlite", "-o", "{d}/rep"], 2, "store"),
    ("report-output-is-file", ["report", "{d}/foreign.sqlite", "-o", "{d}/afile"], 2, "afile"),
    ("plot-unknown-format", ["plot", "{d}/g.g2o", "-o", "{d}/x.jpg"], 2, ".png"),
    (
        "plot-labels-of-another-graph",
        ["plot", "{d}/g.g2o", "-o", "{d}/x.png", "--labels", "{d}/inj.labels.json"],
        2,
        "labels",
    ),
    ("plot-unknown-method", ["plot", "{d}/g.g2o", "-o", "{d}/x.png", "-m", "nosuch"], 2, "nosuch"),
    (
        "plot-labels-not-utf8",
        ["plot", "{d}/g.g2o", "-o", "{d}/x.png", "--labels", "{d}/latin1.json"],
        2,
        "latin1",
    ),
]


def test_the_suite_covers_at_least_40_classes():
    assert len({c[0] for c in CASES}) == len(CASES) >= 40


@pytest.mark.parametrize("argv,code,message", [c[1:] for c in CASES], ids=[c[0] for c in CASES])
def test_bad_input(template, tmp_path, argv, code, message):
    d = tmp_path / "case"
    subprocess.run(["cp", "-a", str(template), str(d)], check=True)
    before = _files(d)
    args = [a.replace("{d}", str(d)) for a in argv]
    env = dict(os.environ, COLUMNS="80", LOOPSIEVE_DEBUG="1")  # an unforeseen error shows its traceback
    r = subprocess.run(
        [sys.executable, "-m", "loopsieve", *args],
        capture_output=True,
        text=True,
        cwd=d,
        env=env,
        timeout=120,
    )
    lines = [ln for ln in r.stderr.splitlines() if ln.strip()]
    assert "Traceback" not in r.stderr, r.stderr
    assert r.returncode == code, (r.returncode, r.stderr)
    assert len(lines) == 1 and lines[0].startswith("error: "), r.stderr
    assert message.lower() in lines[0].lower(), lines[0]
    assert len(lines[0]) < 400, lines[0]
    assert _files(d) == before, "the command wrote or changed files"
    json.dumps(r.stdout)  # stdout is text
