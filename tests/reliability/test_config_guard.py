"""Runs that refuse what does not belong together, before any work: a resume with other arguments, a
bad config value, a dataset of another env, a model used with another env / split."""

from __future__ import annotations

import pytest
import torch

from aniso_rl.training import ConfigMismatchError, ModelMismatchError, load_world_model

from .conftest import compose, run_recipe, smoke_overrides, train_recipe


def _short(data, out, *extra):
    return smoke_overrides(data, out, "preset.train.steps=4", "preset.train.checkpoint_every=2", *extra)


def test_rerun_with_other_training_arguments_is_refused_listing_the_keys(smoke_data, tmp_path):
    recipe = train_recipe()
    out = tmp_path / "run"
    recipe.train(compose(_short(smoke_data, out)))
    with pytest.raises(ConfigMismatchError) as err:
        recipe.train(compose(_short(smoke_data, out, "coeff=0.5", "preset.train.lr=0.01")))
    msg = str(err.value)
    assert "coeff: 0.09 -> 0.5" in msg and "preset.train.lr: 0.001 -> 0.01" in msg and "kappa" not in msg
    # Evaluation-only settings may change (they do not affect training) ...
    recipe.train(compose(_short(smoke_data, out, "preset.eval.num_pairs=7", "preset.eval.seed=5")))
    # ... and an explicit override resumes anyway.
    result = recipe.train(compose(_short(smoke_data, out, "coeff=0.5", "allow_config_change=true")))
    assert result["steps"] == 4


def test_a_moved_run_directory_resumes_and_another_split_seed_is_refused(smoke_data, tmp_path, caplog):
    import logging
    import shutil

    recipe = train_recipe()
    first = tmp_path / "run"
    recipe.train(compose(_short(smoke_data, first, "preset.train.steps=2")))
    moved = tmp_path / "moved"
    shutil.move(first, moved)
    # out_dir and the planner do not change what is trained: the moved run resumes at its step 2.
    with caplog.at_level(logging.INFO, logger="train_lewm"):
        recipe.train(compose(_short(smoke_data, moved, "preset.train.steps=2", "preset.planning.optim_steps=1",
                                    "planner=mppi")))
    assert "resumed at step 2 / 2" in caplog.text and (moved / "model.pt").is_file()
    # The episode split does: the training clips would come from other episodes.
    with pytest.raises(ConfigMismatchError, match="split_seed: 3072 -> 0"):
        recipe.train(compose(_short(smoke_data, moved, "preset.train.steps=2", "split_seed=0")))


def test_rerun_with_another_dataset_is_refused(smoke_data, tmp_path):
    import shutil

    recipe = train_recipe()
    out = tmp_path / "run"
    recipe.train(compose(_short(smoke_data, out)))
    copy = tmp_path / "copy"
    shutil.copytree(smoke_data, copy)
    with pytest.raises(ConfigMismatchError, match="data_dir"):
        recipe.train(compose(_short(copy, out)))


@pytest.mark.parametrize("override, message", [
    ("kappa=0.5", "kappa must be >= 1.0"),
    ("coeff=-1", "coeff must be >= 0.0"),
    ("device=cuda" if not torch.cuda.is_available() else "device=cuda:99", "CUDA"),
    ("logger=foo", "unknown logger 'foo'"),
    ("preset.train.batch_size=0", "batch_size"),
])
def test_bad_config_fails_before_any_data_is_collected(tmp_path, override, message):
    data = tmp_path / "never_collected"
    with pytest.raises((ValueError, TypeError), match=message):
        train_recipe().train(compose(_short(data, tmp_path / "out", override)))
    assert not data.exists()


def test_env_and_dataset_must_match(smoke_data, tmp_path):
    from aniso_rl.data import DatasetMismatchError

    with pytest.raises(DatasetMismatchError, match="PushT"):
        train_recipe().train(compose(_short(smoke_data, tmp_path / "out", "env=pusht")))


def test_model_file_refuses_another_env_resolution_or_split(smoke_data, smoke_checkpoint):
    from aniso_rl.data import load_dataset

    meta = load_dataset(smoke_data).meta
    model, record = load_world_model(smoke_checkpoint, env="tworoom", resolution=32, dataset_meta=meta,
                                     split_seed=3072, val_fraction=0.2)
    assert record.split_seed == 3072 and model.config.image_size == 32
    with pytest.raises(ModelMismatchError, match="env: the model was trained with 'tworoom', used with 'pusht'"):
        load_world_model(smoke_checkpoint, env="pusht")
    with pytest.raises(ModelMismatchError, match="resolution"):
        load_world_model(smoke_checkpoint, resolution=64)
    with pytest.raises(ModelMismatchError, match="split_seed.*training episodes"):
        load_world_model(smoke_checkpoint, dataset_meta=meta, split_seed=0)
    with pytest.raises(ModelMismatchError, match="val_fraction"):
        load_world_model(smoke_checkpoint, dataset_meta=meta, val_fraction=0.5)


def test_evaluating_a_tworoom_model_on_pusht_is_refused(smoke_data, smoke_checkpoint, tmp_path):
    from aniso_rl.data import DatasetMismatchError
    from aniso_rl.eval import EvaluationConfig, evaluate_checkpoint

    with pytest.raises((DatasetMismatchError, ModelMismatchError), match="(?i)pusht"):
        evaluate_checkpoint(smoke_checkpoint, smoke_data, EvaluationConfig(num_pairs=2), env_name="pusht",
                            out_dir=tmp_path / "eval")
    with pytest.raises(ModelMismatchError, match="split_seed"):
        evaluate_checkpoint(smoke_checkpoint, smoke_data, EvaluationConfig(num_pairs=2, split_seed=1),
                            env_name="tworoom", out_dir=tmp_path / "eval")


def test_recipe_exits_nonzero_with_the_message(tmp_path):
    run = run_recipe(_short(tmp_path / "data", tmp_path / "out", "kappa=0.5"))
    assert run.returncode != 0 and "kappa must be >= 1.0" in run.stderr
    assert not (tmp_path / "data").exists()


def test_a_checkpoint_written_before_the_model_name_existed_resumes_as_lewm_and_not_as_another_model(
        smoke_data, tmp_path, caplog):
    import logging

    from aniso_rl.training.checkpoints import load_checkpoint, save_checkpoint

    recipe = train_recipe()
    out = tmp_path / "run"
    recipe.train(compose(_short(smoke_data, out, "preset.train.steps=2")))
    path = out / "checkpoint.pt"
    state = load_checkpoint(path, map_location="cpu")
    del state["config"]["preset"]["model"]["name"]  # as the runs recorded before the world-model registry
    save_checkpoint(state, path)
    with caplog.at_level(logging.INFO, logger="train_lewm"):
        recipe.train(compose(_short(smoke_data, out, "preset.train.steps=2")))  # resumes as LeWM
    assert "resumed at step 2 / 2" in caplog.text
    state = load_checkpoint(path, map_location="cpu")
    del state["config"]["preset"]["model"]["name"]
    save_checkpoint(state, path)
    with pytest.raises(ConfigMismatchError, match="preset.model.name: 'lewm' -> 'frozen_encoder'"):
        recipe.train(compose(_short(smoke_data, out, "preset.train.steps=2", "preset.model.name=frozen_encoder")))
