"""One default for what flies and what is measured: `RuntimeConfig()`, `statrack fly` and
`statrack eval` build the same tracker settings when no option is given, and a replay reruns a
flight with the settings it recorded, not with today's defaults."""

from dataclasses import asdict, replace
from types import SimpleNamespace

import pytest
import torch

from companion.cli import build_parser
from companion.commands import eval as eval_command
from companion.commands import fly, replay
from tracker.paths import DEFAULT_PATH, DEFAULT_POSTPROCESS, POSTPROCESS
from tracker.runtime import RuntimeConfig, runtime_from_options
from training.evaluate import TrackerSpec

FLY_ARGV = ["fly", "--sim"]
EVAL_ARGV = ["eval", "--dataset", "synthetic", "--tracker", "statrack_tiny", "--out", "unused"]


@pytest.fixture(autouse=True)
def _keep_torch_threads():
    threads = torch.get_num_threads()  # a replayed tracker is built with the command's threads
    yield
    torch.set_num_threads(threads)


def _parse(argv):
    return build_parser().parse_args(argv)


def test_fly_and_eval_defaults_are_runtime_config_defaults():
    default = RuntimeConfig()
    flown = fly.runtime_config(_parse(FLY_ARGV))
    (spec,) = eval_command.tracker_specs(_parse(EVAL_ARGV))
    assert flown == default
    assert spec.runtime() == default
    assert TrackerSpec("statrack_tiny").runtime() == default  # the Python API's evaluation too


def test_the_default_is_one_network_pass_on_an_exact_path():
    default = RuntimeConfig()
    assert default.flip_average is False
    assert DEFAULT_PATH == default.path == "auto"
    assert {k: getattr(default, k) for k in POSTPROCESS[DEFAULT_POSTPROCESS]} == POSTPROCESS[DEFAULT_POSTPROCESS]
    assert runtime_from_options() == default


def test_the_other_presets_stay_options():
    mirrored = fly.runtime_config(_parse(FLY_ARGV + ["--postprocess", "damped-flip"]))
    assert mirrored.flip_average is True and mirrored != RuntimeConfig()
    (spec,) = eval_command.tracker_specs(_parse(EVAL_ARGV + ["--postprocess", "ostrack", "--path", "reference"]))
    assert spec.runtime() == RuntimeConfig(path="reference", **POSTPROCESS["ostrack"])
    with pytest.raises(ValueError, match="unknown post-processing"):
        runtime_from_options(postprocess="mirror")


@pytest.mark.parametrize("argv", [FLY_ARGV, EVAL_ARGV])
def test_help_names_the_real_default(argv):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[argv[0]]
    action = next(a for a in sub._actions if a.dest == "postprocess")
    assert action.default == DEFAULT_POSTPROCESS
    assert f"default {DEFAULT_POSTPROCESS}," in action.help and "default: damped-flip" not in action.help


def test_onnxruntime_has_no_auto_path():
    assert RuntimeConfig(backend="onnxruntime").path == "reference"
    with pytest.raises(ValueError):
        RuntimeConfig(backend="onnxruntime", path="fast-bf16")


def _replayed_config(recorded_runtime, tracker="same"):
    recording = SimpleNamespace(config={"tracker": {"spec": "statrack_tiny", "checkpoint": None,
                                                    "runtime": recorded_runtime}})
    args = _parse(["replay", "unused.mcap", "--tracker", tracker])
    return replay._tracker(args, recording, threads=1).config


def test_replay_reruns_a_flight_with_the_settings_it_recorded():
    flown = asdict(replace(RuntimeConfig(path="reference"), flip_average=True, update_min_iou=0.3, size_lr=0.5))
    assert asdict(_replayed_config(flown)) == flown


def test_replay_fills_settings_a_flight_predates_with_what_it_flew():
    # a flight recorded before size_lr, lost_score, update_min_iou and flip_average existed
    old = {k: v for k, v in asdict(RuntimeConfig(path="reference")).items()
           if k not in ("size_lr", "lost_score", "update_min_iou", "flip_average")}
    config = _replayed_config(old)
    assert config.size_lr is None and config.lost_score == 0.0  # OSTrack's box as is
    assert config.update_min_iou == 0.0  # the paper's template rule
    assert config.flip_average is False


def test_replay_of_a_flight_without_a_spiking_tracker_uses_the_default():
    config = _replayed_config(None, tracker="statrack_tiny")
    assert replace(config, path="auto") == RuntimeConfig()  # auto resolved: fresh weights run the reference
