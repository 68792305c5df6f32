"""What `statrack bench tracker` times, and how long that should take: the runs of a benchmark
(model x inference mode on the reference, model x fast path in integer mode), the network passes
each makes, and an estimate of the whole from the reference's measured time per frame.

No torch here, so that the CLI states its defaults and rejects a bad list before importing it.

The default is what a user picks between: the reference and the fast paths that give its boxes
bit for bit (int8 on a grid checkpoint), of both models, in integer mode. Every path in both
modes ran past 15 minutes on a 2-core AVX2 CPU (bf16 emulated there, spike mode ~3x the
reference, each compiled path a compile of a minute or more); `--paths all --modes all` still
times that.
"""

from __future__ import annotations

from dataclasses import dataclass

from .paths import EXACT_PATHS, PATHS

FAST_PATHS = tuple(p for p in PATHS if p != "reference")  # timed against the reference in integer mode
# compiled-int8 is exact too, but its compile alone takes minutes on two cores and its frames
# are int8's; name it (or all) to time it.
DEFAULT_PATHS = tuple(p for p in EXACT_PATHS if not p.startswith("compiled"))
MODES = ("integer", "spikes")
DEFAULT_MODES = ("integer",)  # spike mode is the energy-accounting reference, not a way to fly
DEFAULT_MODELS = ("statrack", "statrack_s")
ALL = "all"

MEMORY_FRAMES = 8  # frames of the separate, untimed pass that samples peak memory
MODE_SAMPLES = 2  # random crops per mode on which integer and spike mode are compared

# Rough cost of each run relative to the reference in integer mode, for the estimate: time per
# frame as a multiple of the reference's, and the build (threshold fitting, compile, export) in
# seconds plus reference frames. From runs on 2-core x86 machines; the estimate says it is one.
# bf16 without native support (no avx512_bf16 / amx_bf16) is emulated and slow.
FRAME_COST = {"spikes": 3.0, "fast-fp32": 1.0, "fast-bf16": 1.0, "compiled-fp32": 1.0, "compiled-bf16": 1.0,
              "int8": 0.1, "compiled-int8": 0.1, "onnxruntime": 1.0, "onnxruntime-int8": 1.0}
EMULATED_BF16_FRAME_COST = 5.0
BUILD_SECONDS = {"int8": 2.0, "compiled-fp32": 90.0, "compiled-bf16": 90.0, "compiled-int8": 92.0,
                 "onnxruntime": 15.0, "onnxruntime-int8": 30.0}
BUILD_FRAMES = {"int8": 8.0, "compiled-int8": 8.0}


@dataclass(frozen=True)
class BenchRun:
    """One timed tracker: `model` in `mode` on `path`."""

    model: str
    mode: str
    path: str

    @property
    def label(self) -> str:
        return self.mode if self.path == "reference" else self.path


def parse_choice_list(text: str | None, default: tuple[str, ...], choices: tuple[str, ...], what: str) -> tuple[str, ...]:
    """A comma list of `choices`: None -> `default`, 'all' -> every choice, '' -> none.
    ValueError naming the unknown words."""
    if text is None:
        return default
    if text.strip() == ALL:
        return choices
    words = tuple(w.strip() for w in text.split(",") if w.strip())
    unknown = [w for w in words if w not in choices]
    if unknown:
        raise ValueError(f"unknown {what}: {', '.join(unknown)} (choose from {', '.join(choices)}, or {ALL})")
    return words


def plan_runs(models: list[str], modes: tuple[str, ...], paths: tuple[str, ...]) -> list[BenchRun]:
    """The runs in the order they are timed: per model, each mode on the reference, then each
    fast path in integer mode (only if integer mode is timed: it is what they are compared with)."""
    runs = []
    for model in models:
        runs += [BenchRun(model, mode, "reference") for mode in modes]
        if "integer" in modes:
            runs += [BenchRun(model, "integer", path) for path in paths]
    return runs


def run_passes(run: BenchRun, frames: int, warmup: int) -> int:
    """Network passes of one run: warm-up and timed updates, the memory pass (over the first
    MEMORY_FRAMES of the same frames) and, for a fast path, the open-loop pass over the
    reference's crops."""
    updates = warmup + frames
    return updates + min(MEMORY_FRAMES, updates) + (updates if run.path != "reference" else 0)


def check_passes(modes: tuple[str, ...]) -> int:
    """Passes of the integer-vs-spike check per model (one integer pass for the firing rate alone)."""
    return MODE_SAMPLES * 2 if "spikes" in modes else 1


def frame_cost(run: BenchRun, native_bf16: bool) -> float:
    """Time per frame of `run` as a multiple of the reference's in integer mode."""
    if run.path == "reference":
        return FRAME_COST["spikes"] if run.mode == "spikes" else 1.0
    if "bf16" in run.path and not native_bf16:
        return EMULATED_BF16_FRAME_COST
    return FRAME_COST[run.path]


def estimate_seconds(runs: list[BenchRun], reference_seconds: dict[str, float], frames: int, warmup: int,
                     modes: tuple[str, ...], native_bf16: bool) -> float:
    """Expected wall time of `runs`, given the measured seconds per frame of each model's
    reference in integer mode."""
    total = 0.0
    for run in runs:
        ref = reference_seconds[run.model]
        total += run_passes(run, frames, warmup) * frame_cost(run, native_bf16) * ref
        total += BUILD_SECONDS.get(run.path, 0.0) + BUILD_FRAMES.get(run.path, 0.0) * ref
    for model, ref in reference_seconds.items():
        per_pass = (1.0 + FRAME_COST["spikes"]) / 2 if "spikes" in modes else 1.0
        total += check_passes(modes) * per_pass * ref
    return total


def total_passes(runs: list[BenchRun], frames: int, warmup: int) -> int:
    """Network passes of every run: the progress bar's length."""
    return sum(run_passes(run, frames, warmup) for run in runs)


def has_native_bf16(cpu_flags: set[str]) -> bool:
    """True when the CPU computes bf16 itself (AVX-512 BF16 or AMX) instead of emulating it."""
    return bool(cpu_flags & {"avx512_bf16", "amx_bf16"})


def format_duration(seconds: float) -> str:
    """'45 s', '3.2 min' or '1.4 h'."""
    if seconds < 90:
        return f"{seconds:.0f} s"
    if seconds < 5400:
        return f"{seconds / 60:.1f} min"
    return f"{seconds / 3600:.1f} h"
