"""Training configuration: shipped files parse, unknown keys and bad values are refused."""

import dataclasses
from pathlib import Path

import pytest

from tracker.config import ConfigError
from training.config import LossConfig, TrainConfig, load_train_config

CONFIGS = Path(__file__).resolve().parents[1] / "configs" / "train"
VALIDATION_FOUR = {"uav123_10fps_boat5", "uav123_10fps_car14", "uav123_10fps_person11", "uavdt_S1606"}


def test_defaults_are_the_papers_recipe():
    cfg = TrainConfig()
    assert (cfg.optim.batch_size, cfg.optim.lr, cfg.optim.weight_decay) == (32, 6e-5, 1e-4)
    assert (cfg.optim.epochs, cfg.optim.lr_drop_epoch, cfg.data.samples_per_epoch) == (300, 240, 60000)
    assert (cfg.loss.focal_weight, cfg.loss.giou_weight, cfg.loss.l1_weight, cfg.loss.similarity_weight) == (1, 2, 5, 0.5)
    assert (cfg.loss.lambda_base, cfg.loss.beta, cfg.loss.eta) == (0.1, 0.05, 10.0)


@pytest.mark.parametrize("name", sorted(p.name for p in CONFIGS.glob("*.yaml")))
def test_shipped_configs_load(name):
    cfg = load_train_config(CONFIGS / name)
    assert cfg.data.datasets and cfg.optim.batch_size > 0


def test_the_second_stage_starts_from_the_demo_model_and_keeps_the_validation_sequences_out():
    demo, stage = (load_train_config(CONFIGS / n) for n in ("demo.yaml", "demo_finetune.yaml"))
    assert stage.init_from == f"{demo.output_dir}/model.pt" and stage.model == demo.model
    assert stage.output_dir != demo.output_dir
    assert set(stage.data.datasets[2].exclude) == VALIDATION_FOUR  # v2's split, the model it started from
    assert stage.optim.max_minutes <= 28  # demo.yaml took 91.9 min: both stages inside 2 hours


def test_the_look_alike_experiment_differs_from_the_demo_recipe_only_in_its_data():
    demo, look_alike = (load_train_config(CONFIGS / n) for n in ("demo.yaml", "demo_lookalike.yaml"))
    assert [d.near_distractor for d in demo.data.datasets] == [0.0, 0.0, 0.0]
    assert [d.near_distractor for d in look_alike.data.datasets] == [0.5, 0.0, 0.0]
    assert look_alike.data.datasets[2].weight == 2.5 and demo.data.datasets[2].weight == 1.5
    # measured against v2, whose schedule was 10 epochs with the lr drop after 8; v4 trains 13 / 11
    v2_schedule = dataclasses.replace(demo.optim, epochs=10, lr_drop_epoch=8)
    assert (v2_schedule, demo.loss, demo.seed, demo.model) == (look_alike.optim, look_alike.loss, look_alike.seed,
                                                               look_alike.model)


def _data_with_exclude(cfg, exclude):
    """A config's datasets with the real one's exclude list swapped, to compare everything else."""
    return (*cfg.data.datasets[:2], dataclasses.replace(cfg.data.datasets[2], exclude=exclude))


def test_the_selection_run_holds_out_four_more_aerial_sequences_and_nothing_else_changes():
    """The recipe comparison is only fair if the selection split is the one difference from the
    look-alike recipe on v4's schedule, and the four validation sequences stay out as well."""
    look_alike, select = (load_train_config(CONFIGS / n) for n in ("demo_lookalike.yaml", "demo_lookalike_select.yaml"))
    validation = set(look_alike.data.datasets[2].exclude)
    selection = set(select.data.datasets[2].exclude) - validation
    assert validation <= set(select.data.datasets[2].exclude) and len(selection) == 4
    assert all(n.startswith(("uav123_10fps_", "uavdt_")) for n in selection)
    assert _data_with_exclude(select, look_alike.data.datasets[2].exclude) == look_alike.data.datasets
    assert dataclasses.replace(look_alike.optim, epochs=13, lr_drop_epoch=11) == select.optim
    assert (select.loss, select.seed, select.model, select.validation.every) == (look_alike.loss, look_alike.seed,
                                                                                 look_alike.model, 500)


def test_the_harder_split_pair_differs_only_in_the_recipe_and_holds_out_the_same_eight():
    demo, look_alike = (load_train_config(CONFIGS / n) for n in ("demo.yaml", "demo_lookalike_select.yaml"))
    plain, shadowed = (load_train_config(CONFIGS / n) for n in ("demo_split2.yaml", "demo_lookalike_split2.yaml"))
    held_out = set(plain.data.datasets[2].exclude)
    assert held_out == set(shadowed.data.datasets[2].exclude) and len(held_out) == 8
    assert set(demo.data.datasets[2].exclude) <= held_out
    assert not held_out & (set(look_alike.data.datasets[2].exclude) - set(demo.data.datasets[2].exclude))
    for base, run in ((demo, plain), (look_alike, shadowed)):
        assert _data_with_exclude(run, base.data.datasets[2].exclude) == base.data.datasets
        assert (run.optim, run.loss, run.seed) == (base.optim, base.loss, base.seed)
    assert plain.output_dir != shadowed.output_dir


def test_overrides_reach_nested_and_listed_fields():
    cfg = load_train_config(CONFIGS / "statrack.yaml", ["optim.lr=1e-4", "data.datasets.0.root=/data/g",
                                                         "loss.mi=fixed", "data.num_workers=0"])
    assert cfg.optim.lr == 1e-4 and cfg.data.datasets[0].root == "/data/g" and cfg.loss.mi == "fixed"
    assert isinstance(cfg.data.datasets, tuple) and cfg.data.num_workers == 0


@pytest.mark.parametrize("override,message", [
    (["optim.lrr=1"], "unknown keys lrr"),
    (["loss.mi=sometimes"], "must be one of none, fixed, adaptive"),
    (["optim.batch_size=big"], "expected int"),
    (["optim.lr=fast"], "expected a number"),
    (["data.datasets.9.root=x"], "not an index"),
    (["seed"], "section.key=value"),
])
def test_bad_overrides_are_refused_clearly(override, message):
    with pytest.raises(ConfigError, match=message):
        load_train_config(CONFIGS / "statrack.yaml", override)


def test_missing_and_broken_files(tmp_path):
    with pytest.raises(ConfigError, match="not found"):
        load_train_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("optim: [1, 2\n")
    with pytest.raises(ConfigError, match="not valid YAML: line 2, column 1") as caught:
        load_train_config(bad)
    assert "\n" not in str(caught.value)
    binary = tmp_path / "binary.yaml"
    binary.write_bytes(b"\xff\xfe\x00garbage")
    with pytest.raises(ConfigError, match="not a text file"):
        load_train_config(binary)
    assert LossConfig().statistics_network == "conv"


def test_the_grid_fine_tune_starts_from_the_demo_model_with_its_data():
    demo, grid = (load_train_config(CONFIGS / n) for n in ("demo.yaml", "demo_grid.yaml"))
    assert grid.init_from == demo.output_dir + "/model.pt" and demo.init_from is None
    assert grid.optim.weight_grid and not demo.optim.weight_grid
    # v2's data: only the four validation sequences held out (v5 also holds out the harder split)
    assert set(grid.data.datasets[2].exclude) == VALIDATION_FOUR
    assert _data_with_exclude(grid, demo.data.datasets[2].exclude) == demo.data.datasets
    assert grid.model == demo.model


def test_the_shipped_recipe_is_the_split_2_run_and_keeps_the_validation_four_out():
    """v5 was trained through demo_split2.yaml; demo.yaml must reproduce it, output folder aside."""
    demo, split2 = (load_train_config(CONFIGS / n) for n in ("demo.yaml", "demo_split2.yaml"))
    assert dataclasses.replace(split2, output_dir=demo.output_dir) == demo
    assert VALIDATION_FOUR <= set(demo.data.datasets[2].exclude)


def test_the_second_seed_run_is_the_shipped_recipe_with_only_the_seed_changed():
    demo, seed2 = (load_train_config(CONFIGS / n) for n in ("demo.yaml", "demo_seed2.yaml"))
    assert seed2.seed != demo.seed and seed2.output_dir != demo.output_dir
    assert dataclasses.replace(seed2, seed=demo.seed, output_dir=demo.output_dir) == demo


def test_a_derived_config_inherits_its_base_and_changes_only_what_it_states(tmp_path):
    (tmp_path / "base.yaml").write_text(
        "model: statrack_tiny\nseed: 4\noptim: {lr: 0.01, epochs: 3}\n"
        "data:\n  datasets:\n    - {kind: synthetic, count: 10}\n    - {kind: synthetic, count: 20, first_seed: 50}\n")
    (tmp_path / "sub").mkdir()
    derived = tmp_path / "sub" / "derived.yaml"
    derived.write_text("base: ../base.yaml\noptim: {epochs: 5}\ndata.datasets.1.weight: 2.0\n")
    base, child = load_train_config(tmp_path / "base.yaml"), load_train_config(derived)
    assert child.optim.epochs == 5 and child.optim.lr == 0.01 and child.seed == 4  # mappings merge
    assert child.data.datasets[1].weight == 2.0 and child.data.datasets[1].first_seed == 50
    assert dataclasses.replace(child, optim=base.optim, data=base.data) == base
    # the command line still wins over both files
    assert load_train_config(derived, ["optim.epochs=7"]).optim.epochs == 7
    # a list written out replaces the base's list whole
    derived.write_text("base: ../base.yaml\ndata:\n  datasets:\n    - {kind: synthetic, count: 30}\n")
    assert [d.count for d in load_train_config(derived).data.datasets] == [30]


@pytest.mark.parametrize("text,message", [
    ("base: missing.yaml\n", "not found: .*missing.yaml \\(the base of"),
    ("base: loop.yaml\n", "cycle"),
    ("base: [a.yaml]\n", "base must be the path"),
    ("base: ok.yaml\ndata.datasets.3.weight: 1\n", "loop.yaml: override data.datasets.3.weight"),
])
def test_bad_base_configs_are_refused_clearly(tmp_path, text, message):
    (tmp_path / "ok.yaml").write_text("model: statrack_tiny\ndata:\n  datasets:\n    - {kind: synthetic}\n")
    (tmp_path / "loop.yaml").write_text(text)
    with pytest.raises(ConfigError, match=message):
        load_train_config(tmp_path / "loop.yaml")


def test_the_continuation_stages_differ_from_the_degraded_stage_only_where_they_say():
    """demo_real_continued is demo_real_degraded with the degradations off, and
    demo_real_distractors is the continuation with pasted distractors: each comparison between
    them is about that one change."""
    degraded, continued, distractors = (load_train_config(CONFIGS / n) for n in (
        "demo_real_degraded.yaml", "demo_real_continued.yaml", "demo_real_distractors.yaml"))
    assert continued.data.motion_blur_prob == continued.data.jpeg_prob == continued.data.search_rotation_prob == 0
    assert degraded.data.motion_blur_prob > 0 and degraded.data.jpeg_prob > 0 and degraded.data.search_rotation_prob > 0
    undegraded = dataclasses.replace(degraded.data, motion_blur_prob=0.0, jpeg_prob=0.0, search_rotation_prob=0.0)
    assert dataclasses.replace(degraded, data=undegraded, output_dir=continued.output_dir) == continued
    assert distractors.data.distractor_paste_prob > 0 and continued.data.distractor_paste_prob == 0
    unpasted = dataclasses.replace(distractors.data, distractor_paste_prob=0.0,
                                   distractor_paste_kinds=continued.data.distractor_paste_kinds)
    assert dataclasses.replace(distractors, data=unpasted, output_dir=continued.output_dir) == continued
