"""Smoke test of recipes/collect_data.py on a tiny budget (hydra config -> dataset -> summary)."""

import importlib.util
from pathlib import Path

import aniso_envs.tworoom  # noqa: F401  (imported, not skip-guarded: a broken env must fail these tests)
import pytest
from hydra import compose, initialize_config_dir

from aniso_rl.data import load_dataset

RECIPES = Path(__file__).parents[2] / "recipes"


def _recipe():
    spec = importlib.util.spec_from_file_location("collect_data_recipe", RECIPES / "collect_data.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_collect_data_recipe(tmp_path, capsys):
    out = tmp_path / "tworoom"
    overrides = ["env=tworoom", "episodes=4", "resolution=32", "workers=1", "max_steps=30", f"out_dir={out}",
                 "progress=false"]
    with initialize_config_dir(config_dir=str(RECIPES / "configs"), version_base=None):
        cfg = compose(config_name="collect_data", overrides=overrides)
    recipe = _recipe()
    recipe.main(cfg)
    printed = capsys.readouterr().out
    ds = load_dataset(out)
    assert ds.num_episodes == 4 and ds.meta["resolution"] == 32
    assert ds.meta["env_kwargs"] == {"terminate_on_success": True}  # the reference TwoRoom data rule
    # an episode ends at success or at max_steps actions: success only ever on its last row
    ids, offsets, lengths = ds.episode_bounds()
    for start, n in zip(offsets.tolist(), lengths.tolist()):
        assert not ds.rows["is_success"][start : start + n - 1].any() and n <= 31
    lines = {line.split()[0]: line.split()[1:] for line in printed.splitlines()[1:] if line.strip()}
    assert lines["episodes"] == ["4"] and lines["frames"] == [str(ds.num_frames)]
    # the summary's success fraction is computed per episode
    info = recipe.summary(ds)
    reached = sum(bool(ds.rows["is_success"][s : s + n].any()) for s, n in zip(offsets.tolist(), lengths.tolist()))
    assert info["episodes_reaching_success"] == pytest.approx(reached / 4)


def test_recipe_verify_flag_checks_an_existing_dataset(tmp_path, capsys):
    from aniso_rl.data import CorruptDatasetError

    out = tmp_path / "tworoom"
    base = ["env=tworoom", "episodes=2", "resolution=16", "workers=1", "max_steps=10", f"out_dir={out}",
            "progress=false"]

    def run(*extra):
        with initialize_config_dir(config_dir=str(RECIPES / "configs"), version_base=None):
            cfg = compose(config_name="collect_data", overrides=base + list(extra))
        _recipe().main(cfg)
        return capsys.readouterr().out

    assert _recipe_line(run(), "checksums_verified")[:2] == ["8", "columns"]  # verify: true by default
    pixels = out / "frames" / "pixels.zst" if (out / "frames").is_dir() else out / "rows" / "pixels.memmap"
    data = bytearray(pixels.read_bytes())
    data[len(data) // 2] ^= 0xFF  # one flipped byte in an existing, complete dataset
    pixels.write_bytes(bytes(data))
    with pytest.raises(CorruptDatasetError, match="'pixels'"):
        run("verify=true")
    assert "checksums_verified" not in run("verify=false")  # structurally intact: loads when not verified


def _recipe_line(printed: str, key: str) -> list[str]:
    lines = {line.split()[0]: line.split()[1:] for line in printed.splitlines()[1:] if line.strip()}
    return lines[key]
