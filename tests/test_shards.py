"""Sharded runs merged give the same verdict and numbers as one full run; ``harness merge`` refuses shards
that are missing, duplicated, foreign, stale or crafted, and then writes nothing."""

from __future__ import annotations

import json
import re
import shutil
from pathlib import Path

import pytest

from harness.cli import main
from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths, share_of
from harness.suite import shard_of
from tests.conftest import stable_results

SCENES = ["far_sphere", "single_flat_sphere", "far_small_sphere", "mirror_ball", "huge_ground_sphere"]



def test_shards_partition_the_scenes():
    scenes = load_scenes(scene_paths(DEFAULT_SCENES_DIR))
    parts = [shard_of(scenes, k, 3) for k in (1, 2, 3)]
    names = sorted(s.name for part in parts for s in part)
    assert names == sorted(s.name for s in scenes)


def test_merged_shards_equal_one_run(tmp_path, capsys):
    for intersector, code in (("rtg-f32", 0), ("naive-f32", 1)):
        base = tmp_path / intersector
        assert main(["run", *SCENES, "--intersector", intersector, "--reports", str(base / "full")]) == code
        shard_dirs = []
        for k in (1, 2):
            main(["run", *SCENES, "--intersector", intersector, "--shard", f"{k}/2", "--reports",
                  str(base / f"shard{k}")])
            shard_dirs.append(str((base / f"shard{k}" / "latest").resolve()))
        assert main(["merge", *shard_dirs, "--reports", str(base / "merged")]) == code
        capsys.readouterr()
        full = json.loads((base / "full" / "latest" / "results.json").read_text())
        merged = json.loads((base / "merged" / "latest" / "results.json").read_text())
        assert merged["verdict"] == full["verdict"]
        assert stable_results(merged["scenes"]) == stable_results(full["scenes"])
        full_cells = {(c["entrant"], c["family"]): c for c in full["stability"]["cells"]}
        merged_cells = {(c["entrant"], c["family"]): c for c in merged["stability"]["cells"]}
        assert stable_results(full_cells) == stable_results(merged_cells)
        for scene in SCENES:
            # The merged scene page is the one-run page: same verdict, metrics, figures; only the footer's
            # command line and the timings differ.
            pages = [_page_content(base / run / "latest" / scene / "index.html") for run in ("full", "merged")]
            assert pages[0] == pages[1], (intersector, scene)


def _page_content(path: Path) -> str:
    text = re.sub(r"[0-9.]+ s\b", "X s", path.read_text())
    return re.sub(r"<footer>.*</footer>", "", text)


def test_bad_shard_option(tmp_path, capsys):
    assert main(["run", "--shard", "3/2", "--reports", str(tmp_path)]) == 2
    assert "K must be in 1..N" in capsys.readouterr().err


# --- merge refuses what does not join (issue 13, point 5) -------------------------------------------------

PAIR = ["far_small_sphere", "single_flat_sphere"]
"""Small shipped scenes in shares 1 and 2 of 2 (crc32 of the name)."""


@pytest.fixture(scope="module")
def shards(tmp_path_factory):
    """Shard runs over a copy of two scenes: 1/2 and 2/2 (rtg-f32), 1/2 again, 2/2 of naive-f32, 1/3."""
    base = tmp_path_factory.mktemp("shards")
    scenes = base / "scenes"
    for name in PAIR:
        shutil.copytree(DEFAULT_SCENES_DIR / name, scenes / name)
    assert [share_of(n, 2) for n in PAIR] == [1, 2]
    runs = {}
    for label, shard, intersector in (("1", "1/2", "rtg-f32"), ("2", "2/2", "rtg-f32"), ("1again", "1/2", "rtg-f32"),
                                      ("2naive", "2/2", "naive-f32"), ("1of3", "1/3", "rtg-f32")):
        reports = base / label
        code = main(["run", "--scenes", str(scenes), "--shard", shard, "--intersector", intersector, "--no-stiff",
                     "--reports", str(reports)])
        assert code in (0, 1)
        runs[label] = (reports / "latest").resolve()
    runs["scenes"] = scenes
    return runs


def merge_fails(tmp_path, capsys, folders, code=2, *parts: str) -> str:
    """``harness merge`` of ``folders`` exits ``code`` with one error line naming ``parts``, no traceback, and
    writes nothing: no report folder, no --json, no --junit, the shards unchanged."""
    before = {f: sorted(p.relative_to(f).as_posix() for p in Path(f).rglob("*")) for f in folders}
    reports, results, junit = tmp_path / "merged", tmp_path / "merged.json", tmp_path / "merged.xml"
    capsys.readouterr()
    assert main(["merge", *map(str, folders), "--reports", str(reports), "--json", str(results),
                 "--junit", str(junit)]) == code
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and "Traceback" not in err, err
    for part in parts:
        assert part in err, err
    assert not reports.exists() and not results.exists() and not junit.exists()
    assert before == {f: sorted(p.relative_to(f).as_posix() for p in Path(f).rglob("*")) for f in folders}
    return err


def crafted(tmp_path, folder: Path, edit) -> Path:
    """A copy of a shard's run folder whose results.json ``edit(summary)`` changed (or replaced: its result)."""
    copy = tmp_path / f"crafted-{folder.name}"
    shutil.copytree(folder, copy, symlinks=True)
    summary = json.loads((copy / "results.json").read_text())
    changed = edit(summary)
    (copy / "results.json").write_text(changed if isinstance(changed, str) else json.dumps(summary))
    return copy


def test_a_shard_records_its_run(shards):
    summary = json.loads((shards["1"] / "results.json").read_text())
    other = json.loads((shards["1again"] / "results.json").read_text())
    assert summary["shard"]["k"] == 1 and summary["shard"]["n"] == 2 and summary["intersector"] == "rtg-f32"
    assert sorted(summary["shard"]["plan"]) == PAIR and summary["run_id"] != other["run_id"]
    assert summary["shard"]["scenes_dir"] == str(shards["scenes"].resolve())


def test_the_shards_merge(tmp_path, shards, capsys):
    assert main(["merge", str(shards["2"]), str(shards["1"]), "--reports", str(tmp_path / "m")]) == 0
    merged = json.loads((tmp_path / "m" / "latest" / "results.json").read_text())
    assert sorted(s["name"] for s in merged["scenes"]) == PAIR and merged["shard"] is None
    assert [s["k"] for s in merged["shards"]] == [1, 2]


def test_one_shard_of_two(tmp_path, shards, capsys):
    merge_fails(tmp_path, capsys, [shards["1"]], 2, "missing shard 2/2")


def test_the_same_shard_twice(tmp_path, shards, capsys):
    merge_fails(tmp_path, capsys, [shards["1"], shards["1"], shards["2"]], 2, "run_id", "given twice")


def test_two_runs_of_one_shard(tmp_path, shards, capsys):
    merge_fails(tmp_path, capsys, [shards["1"], shards["1again"], shards["2"]], 2, "shard.k",
                "shard 1/2 given twice")


def test_shards_of_another_n(tmp_path, shards, capsys):
    merge_fails(tmp_path, capsys, [shards["1"], shards["1of3"]], 2, str(shards["1of3"] / "results.json"),
                "shard.n", "foreign")


def test_shards_of_another_intersector(tmp_path, shards, capsys):
    merge_fails(tmp_path, capsys, [shards["1"], shards["2naive"]], 2, "intersector", "naive-f32", "foreign")


def test_shards_of_another_scene_set(tmp_path, shards, capsys):
    other = crafted(tmp_path, shards["2"], lambda s: s["shard"]["plan"].update(mirror_ball="0" * 64))
    merge_fails(tmp_path, capsys, [shards["1"], other], 2, "shard.plan", "mirror_ball", "foreign")


def test_not_a_shard(tmp_path, shards, capsys):
    plain = crafted(tmp_path, shards["2"], lambda s: s.update(shard=None))
    merge_fails(tmp_path, capsys, [shards["1"], plain], 2, str(plain / "results.json"), "shard: missing")


@pytest.mark.parametrize("name", ["../../../x", "/tmp/harness-merge-x", "a/b", "..", "index.html", "results.json",
                                  "stiff_far.png", ""])
def test_unsafe_scene_names(tmp_path, shards, capsys, name):
    def rename(summary):
        record = next(r for r in summary["scenes"] if r["name"] == "single_flat_sphere")
        record["name"] = name
        record["files"]["page"] = f"{name}/index.html"

    bad = crafted(tmp_path, shards["2"], rename)
    merge_fails(tmp_path, capsys, [shards["1"], bad], 2, str(bad / "results.json"), "scenes[0].name")
    assert not Path("/tmp/harness-merge-x").exists() and not (tmp_path.parent / "x").exists()


def test_unsafe_name_in_the_plan(tmp_path, shards, capsys):
    bad = crafted(tmp_path, shards["2"], lambda s: s["shard"]["plan"].update({"../x": "0" * 64}))
    merge_fails(tmp_path, capsys, [shards["1"], bad], 2, "shard.plan", "'../x'")


def test_a_symlink_in_a_shard_is_not_followed(tmp_path, shards, capsys):
    bad = crafted(tmp_path, shards["2"], lambda s: None)
    (bad / "single_flat_sphere" / "passwd").symlink_to("/etc/passwd")
    merge_fails(tmp_path, capsys, [shards["1"], bad], 2, str(bad / "single_flat_sphere" / "passwd"), "a symlink")


def _set(path: str, value):
    """An edit of results.json: the value at a dotted path (list indices as numbers) replaced."""
    def edit(summary):
        *parents, last = path.split(".")
        node = summary
        for key in parents:
            node = node[int(key)] if isinstance(node, list) else node[key]
        if value is KeyError:
            del node[last]
        else:
            node[int(last) if isinstance(node, list) else last] = value
    return edit


@pytest.mark.parametrize("edit,key", [
    (_set("scenes", {"x": 1}), "scenes: must be a list"),
    (_set("scenes.0.status", "bogus"), "scenes[0].status: must be one of"),
    (_set("scenes.0.checks.0.value", {"nested": []}), "scenes[0].checks[0].value: must be a number or a string"),
    (_set("scenes.0.checks.0", "not a table"), "scenes[0].checks[0]: must be a table"),
    (_set("scenes.0.seconds", True), "scenes[0].seconds: must be a number"),
    (_set("scenes.0.files.page", "../elsewhere.html"), "scenes[0].files.page"),
    (_set("intersector", KeyError), "intersector: missing"),
    (_set("timings.custom", "fast"), "timings.custom: must be a number"),
    (_set("shard.k", "1"), "shard.k: must be an integer"),
    (_set("shard.k", 5), "shard: K must be in 1..N"),
    (_set("verdict", "maybe"), "verdict: must be one of"),
    (_set("stability", {"verdict": "pass"}), "stability.cells: missing"),
    (lambda s: "[" * 100_000 + "]" * 100_000, "invalid JSON"),
    (lambda s: "[1, 2]", "schema"),
    (lambda s: "{\"schema\": 1, \"scenes\": [", "invalid JSON"),
], ids=lambda v: v if isinstance(v, str) else "")
def test_a_crafted_results_json(tmp_path, shards, capsys, edit, key):
    bad = crafted(tmp_path, shards["2"], edit)
    merge_fails(tmp_path, capsys, [shards["1"], bad], 2, str(bad), key)


def test_a_scene_changed_since_its_shard_ran(tmp_path, shards, capsys):
    scene = shards["scenes"] / "single_flat_sphere" / "scene.toml"
    text = scene.read_text()
    try:
        scene.write_text(text + "\n# edited: any byte counts\n")
        merge_fails(tmp_path, capsys, [shards["1"], shards["2"]], 3, str(scene), "changed since shard 2/2",
                    "stale")
    finally:
        scene.write_text(text)
    assert main(["merge", str(shards["1"]), str(shards["2"]), "--reports", str(tmp_path / "m")]) == 0


def test_shards_of_two_versions_of_a_scene(tmp_path, shards, capsys):
    """One shard ran a scene file that another did not (the scene changed between them): stale, exit 3."""
    edited = crafted(tmp_path, shards["2"], _set("shard.plan.far_small_sphere", "f" * 64))
    merge_fails(tmp_path, capsys, [shards["1"], edited], 3, "shard.plan.far_small_sphere", "changed between them")


def test_empty_shard_option(tmp_path, capsys):
    assert main(["run", "--shard=", "--reports", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: --shard: expected K/N") and err.count("\n") == 1
    assert not (tmp_path / "r").exists()
