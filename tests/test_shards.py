"""Sharded runs merged give the same verdict and numbers as one full run."""

from __future__ import annotations

import json

from harness.cli import main
from harness.scene_folder import DEFAULT_SCENES_DIR, load_scenes, scene_paths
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
            assert (base / "merged" / "latest" / scene / "index.html").is_file()


def test_bad_shard_option(tmp_path, capsys):
    assert main(["run", "--shard", "3/2", "--reports", str(tmp_path)]) == 2
    assert "K must be in 1..N" in capsys.readouterr().err
