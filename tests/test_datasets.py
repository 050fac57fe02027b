"""Tests of the bundled datasets (data/) and of python/loopsieve/datasets.py.

Pure Python: the module is loaded straight from its file, so these tests run before the Rust extension is
built and never import the compiled ``loopsieve`` package.
"""

from __future__ import annotations

import hashlib
import importlib.util
import pathlib
import re
import shutil
import sys

import pytest

REPO = pathlib.Path(__file__).resolve().parents[1]
DATA = REPO / "python" / "loopsieve" / "data"  # package data; the repository's data/ links here
MODULE_FILE = REPO / "python" / "loopsieve" / "datasets.py"


def _load_module():
    name = "_loopsieve_datasets_under_test"
    spec = importlib.util.spec_from_file_location(name, MODULE_FILE)
    assert spec is not None and spec.loader is not None
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module  # dataclasses look the module up while the class is created
    spec.loader.exec_module(module)
    return module


ds = _load_module()

PAPER = {  # name -> file, the datasets of the CPS paper
    "csail": "csail.g2o",
    "manhattan": "manhattan.g2o",
    "intel": "intel_carlone.g2o",
    "bicocca": "bicocca25b.g2o",
    "bicocca-strict": "bicocca25b_1.000.g2o",
}
# name -> (file, loop closures): Bicocca 2009-02-25b at every bundled loop-closure threshold
BICOCCA = {
    "bicocca": ("bicocca25b.g2o", 446),
    "bicocca-0.25": ("bicocca25b_0.250.g2o", 270),
    "bicocca-0.5": ("bicocca25b_0.500.g2o", 122),
    "bicocca-0.75": ("bicocca25b_0.750.g2o", 62),
    "bicocca-strict": ("bicocca25b_1.000.g2o", 23),
}
EXPECTED_NAMES = {
    *PAPER,
    *BICOCCA,
    "intel-vertigo",
    "intel-sesync",
    "manhattan-g2o",
    "m3500",
    "mit",
    "fr079",
    "frh",
    "ais2klinik",
    "city10000",
    "ring",
    "ringcity",
    "kitti00",
    "sphere2500",
    "torus3d",
    "garage",
    "cubicle",
    "smallgrid3d",
    "sphere-bignoise",
}


@pytest.fixture(autouse=True)
def _default_data_dir(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv(ds.ENV_VAR, raising=False)


def _entries():
    return ds.manifest()


def _count(path: pathlib.Path) -> dict:
    """Count a g2o file by plain line parsing."""
    vertices = edges = loops = odometry = 0
    ids: set[int] = set()
    tags: set[str] = set()
    for line in path.read_text().splitlines():
        tokens = line.split()
        if not tokens:
            continue
        tags.add(tokens[0])
        if tokens[0].startswith("VERTEX"):
            vertices += 1
            ids.add(int(tokens[1]))
        elif tokens[0].startswith("EDGE"):
            edges += 1
            a, b = int(tokens[1]), int(tokens[2])
            ids.update((a, b))
            if b == a + 1:
                odometry += 1
            else:
                loops += 1
    dimension = 3 if any(t.startswith(("VERTEX_SE3", "EDGE_SE3")) for t in tags) else 2
    return {
        "vertices": vertices,
        "edges": edges,
        "loop_closures": loops,
        "odometry": odometry,
        "poses": len(ids),
        "dimension": dimension,
        "contiguous": ids == set(range(len(ids))),
        "tags": tags,
    }


def _sources_sha256() -> dict[str, str]:
    """sha256 of every stored file as listed in data/SOURCES.md."""
    table: dict[str, str] = {}
    for line in (DATA / "SOURCES.md").read_text().splitlines():
        match = re.match(r"\| `([^`]+)` \|", line)
        digests = re.findall(r"\b[0-9a-f]{64}\b", line)
        if match and digests:
            table[match.group(1)] = digests[0]
    return table


def test_data_dir_is_the_repository_data_folder() -> None:
    assert ds.data_dir() == DATA.resolve()
    assert (ds.data_dir() / ds.MANIFEST).is_file()


def test_names_unique_and_complete() -> None:
    names = ds.names()
    assert len(names) == len(set(names))
    assert set(names) == EXPECTED_NAMES
    all_names = names + [g.name for g in ds.groundtruths()]
    assert len(all_names) == len(set(all_names)), "dataset and ground-truth names must not collide"
    files = [d.file for d in ds.manifest()]
    assert len(files) == len(set(files))


@pytest.mark.parametrize("name,file", sorted(PAPER.items()))
def test_paper_datasets(name: str, file: str) -> None:
    assert ds.get(name).file == file


def test_intel_is_carlones_1228_pose_graph() -> None:
    intel = ds.get("intel")
    assert (intel.poses, intel.loop_closures) == (1228, 256)
    assert ds.get("intel-vertigo").file == "intel.g2o"
    assert ds.get("intel-vertigo").poses == 943


@pytest.mark.parametrize("entry", _entries(), ids=lambda d: d.name)
def test_file_exists_and_sha256(entry) -> None:
    assert entry.path.is_file(), entry.path
    assert entry.path.parent == DATA or DATA in entry.path.parents
    digest = hashlib.sha256(entry.path.read_bytes()).hexdigest()
    assert digest == entry.sha256
    assert ds.sha256(entry.path) == digest
    assert ds.verify(entry.name)


@pytest.mark.parametrize("entry", _entries(), ids=lambda d: d.name)
def test_counts_match_file(entry) -> None:
    counts = _count(entry.path)
    assert counts["vertices"] == entry.vertices
    assert counts["edges"] == entry.edges
    assert counts["loop_closures"] == entry.loop_closures
    assert counts["odometry"] == entry.odometry
    assert counts["poses"] == entry.poses
    assert counts["dimension"] == entry.dimension
    assert entry.odometry + entry.loop_closures == entry.edges
    assert counts["contiguous"], "pose ids should be 0..poses-1"
    assert counts["tags"] <= {"VERTEX_SE2", "EDGE_SE2", "VERTEX_SE3:QUAT", "EDGE_SE3:QUAT"}


@pytest.mark.parametrize("name", sorted(BICOCCA))
def test_bicocca_thresholds_share_poses_odometry_and_truth(name: str) -> None:
    file, loops = BICOCCA[name]
    entry = ds.get(name)
    assert (entry.file, entry.loop_closures) == (file, loops)
    assert (entry.vertices, entry.poses, entry.odometry, entry.edges) == (8358, 8358, 8357, 8357 + loops)
    threshold = "0.000" if name == "bicocca" else file.removeprefix("bicocca25b_").removesuffix(".g2o")
    assert entry.source == f"ylatif/rrr:datasets/B25b/B25b_{threshold}.g2o"
    assert entry.source_commit == ds.get("bicocca").source_commit
    assert (entry.license, entry.attribution) == (ds.get("bicocca").license, ds.get("bicocca").attribution)
    # the GPS track and per-pose timestamps of bicocca, listed by every Bicocca ground-truth table
    assert entry.groundtruth == "groundtruth/bicocca25b_gt_extended.csv"
    assert entry.timestamps == "groundtruth/bicocca25b_timestamps.txt"
    for truth in ("bicocca-gt-gps", "bicocca-gt-extended", "bicocca-timestamps"):
        assert name in ds.get_groundtruth(truth).datasets, truth

    # the same vertices and odometry as bicocca, line for line; only the loop set differs
    def split(path: pathlib.Path) -> tuple[list[str], list[str]]:
        rest, loop_lines = [], []
        for line in path.read_text().splitlines():
            t = line.split()
            is_loop = t[0].startswith("EDGE") and int(t[2]) != int(t[1]) + 1
            (loop_lines if is_loop else rest).append(line)
        return rest, loop_lines

    rest, loop_lines = split(entry.path)
    assert rest == split(ds.get("bicocca").path)[0]
    assert len(loop_lines) == loops
    assert all(int(x.split()[1]) > int(x.split()[2]) for x in loop_lines)  # newer -> older


def test_bicocca_names_resolve() -> None:
    for name, (file, _) in BICOCCA.items():
        assert ds.resolve(name) == DATA / file
        assert ds.verify(name)
    assert ds.resolve("Bicocca_0.5") == DATA / "bicocca25b_0.500.g2o"
    with pytest.raises(KeyError):  # no alias for the strict set: it is bicocca-strict
        ds.get("bicocca-1.0")


def test_edges_only_files() -> None:
    for name, poses in (("csail", 1045), ("kitti00", 4541)):
        entry = ds.get(name)
        assert entry.vertices == 0
        assert entry.poses == poses


def test_metadata_present() -> None:
    for entry in ds.manifest():
        assert entry.dimension in (2, 3)
        assert re.fullmatch(r"[0-9a-f]{64}", entry.sha256)
        assert re.fullmatch(r"[0-9a-f]{40}", entry.source_commit)
        assert re.fullmatch(r"[\w.-]+/[\w.-]+:\S+", entry.source), entry.source
        assert entry.source_url.startswith("https://github.com/")
        assert entry.attribution.strip() and entry.notes.strip() and entry.license.strip()


def test_sha256_agrees_with_sources_md() -> None:
    listed = _sources_sha256()
    bundled = [(d.file, d.sha256) for d in ds.manifest()] + [(g.file, g.sha256) for g in ds.groundtruths()]
    for file, digest in bundled:
        assert listed.get(file) == digest, file


def test_groundtruth_tables() -> None:
    truths = {g.name: g for g in ds.groundtruths()}
    assert truths
    names = set(ds.names())
    for truth in truths.values():
        assert truth.path.is_file(), truth.path
        assert ds.sha256(truth.path) == truth.sha256
        assert ds.verify(truth.name)
        assert truth.datasets and set(truth.datasets) <= names
        assert truth.file.startswith("groundtruth/")
    gt_files = {g.file: g for g in truths.values()}
    for entry in ds.manifest():
        for extra in (entry.groundtruth, entry.timestamps):
            if extra is not None:
                assert extra in gt_files, extra
                assert entry.name in gt_files[extra].datasets
    assert ds.get("ring").groundtruth == "groundtruth/ring_groundtruth.g2o"
    assert ds.get("manhattan").groundtruth_path == DATA / "groundtruth/manhattan_nodes_groundtruth.dat"
    assert ds.get("csail").groundtruth is None and ds.get("csail").groundtruth_path is None


def test_every_bundled_file_is_listed() -> None:
    listed = {d.file for d in ds.manifest()} | {g.file for g in ds.groundtruths()}
    on_disk = {p.relative_to(DATA).as_posix() for p in DATA.rglob("*") if p.is_file()}
    assert on_disk - listed == {"SOURCES.md", "manifest.toml"}
    assert listed <= on_disk


def test_resolve_name() -> None:
    assert ds.resolve("manhattan") == DATA / "manhattan.g2o"
    assert ds.resolve("intel") == DATA / "intel_carlone.g2o"
    assert ds.resolve("Bicocca_Strict") == DATA / "bicocca25b_1.000.g2o"


def test_resolve_existing_path_wins(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    assert ds.resolve(DATA / "ring.g2o") == DATA / "ring.g2o"
    assert ds.resolve(str(DATA / "ring.g2o")) == DATA / "ring.g2o"
    local = tmp_path / "ring"
    local.write_text("VERTEX_SE2 0 0 0 0\n")
    monkeypatch.chdir(tmp_path)
    assert ds.resolve("ring") == pathlib.Path("ring")  # a local file shadows the bundled name
    assert ds.resolve(local) == local


def test_resolve_unknown() -> None:
    with pytest.raises(FileNotFoundError) as err:
        ds.resolve("no-such-graph.g2o")
    message = str(err.value)
    assert "no file or bundled dataset named 'no-such-graph.g2o'" in message
    assert "run `loopsieve datasets` to list them" in message
    with pytest.raises(FileNotFoundError, match="intel-vertigo"):
        ds.resolve("intel.g2o")  # the bundled intel.g2o is *not* the dataset "intel"
    with pytest.raises(FileNotFoundError, match="did you mean 'manhattan'"):
        ds.resolve("manhatan")


def test_unknown_name_suggests_close_match() -> None:
    with pytest.raises(KeyError) as err:
        ds.get("manhatan")
    message = str(err.value)
    assert "Did you mean 'manhattan'" in message
    for name in ds.names():
        assert name in message  # lists the valid names
    with pytest.raises(KeyError, match="'kitti00'"):
        ds.get("kitti_00")
    with pytest.raises(KeyError):
        ds.verify("no-such-graph")


def test_data_dir_env_override(tmp_path: pathlib.Path, monkeypatch: pytest.MonkeyPatch) -> None:
    ring = ds.get("ring")
    missing = tmp_path / "missing"
    monkeypatch.setenv(ds.ENV_VAR, str(missing))
    with pytest.raises(FileNotFoundError, match="missing"):
        ds.data_dir()

    shutil.copy(DATA / "ring.g2o", tmp_path / "ring.g2o")
    monkeypatch.setenv(ds.ENV_VAR, str(tmp_path))
    with pytest.raises(FileNotFoundError, match="manifest"):
        ds.manifest()
    (tmp_path / "manifest.toml").write_text(
        "[[dataset]]\n"
        'name = "ring"\nfile = "ring.g2o"\ndimension = 2\nvertices = 434\nposes = 434\nedges = 459\n'
        "odometry = 433\nloop_closures = 26\n"
        f'sha256 = "{ring.sha256}"\nsource = "{ring.source}"\nsource_commit = "{ring.source_commit}"\n'
        'license = "x"\nattribution = "x"\nnotes = "copy"\n'
    )
    assert ds.data_dir() == tmp_path.resolve()
    assert ds.names() == ["ring"]
    assert ds.get("ring").path == tmp_path.resolve() / "ring.g2o"
    assert ds.verify("ring")
    with (tmp_path / "ring.g2o").open("a") as fh:
        fh.write("\n")
    assert not ds.verify("ring")
    (tmp_path / "ring.g2o").unlink()
    assert not ds.verify("ring")
    with pytest.raises(FileNotFoundError, match="missing"):
        ds.resolve("ring")


def test_the_repository_data_folder_is_the_package_data() -> None:
    """data/ (used by the Rust tests, benchmarks and docs) is a link to the package's data folder."""
    assert (REPO / "data").resolve() == DATA.resolve() == ds.data_dir().resolve()
