"""One-pass evaluation (OPE): run trackers over a benchmark, one result file per sequence;
metrics and plots read only those files, never the trackers.

Results: <out>/results/<tracker>/<seq>.txt (one x,y,w,h line per frame, 0-based pixels, the
format published raw results use) and <seq>.json (per-frame times, firing rate and energy for
spiking trackers). The .json is written last, atomically: a sequence with one is finished and
a rerun skips it, so an interrupted run resumes where it stopped. Each record carries the
tracker's fingerprint (name, mode, path and the SHA-256 of its weights file), and a rerun with
other weights under the same label is refused instead of silently mixing old and new results.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import logging
import os
import tempfile
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
from multiprocessing import get_context
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np
from tqdm import tqdm

from tracker.base import valid_boxes
from tracker.paths import DEFAULT_PATH, DEFAULT_POSTPROCESS
from tracker.threads import threads_per_worker

from .datasets.benchmarks import BenchmarkSequence

if TYPE_CHECKING:
    from tracker.runtime import RuntimeConfig

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class TrackerSpec:
    """What a worker process needs to build a tracker (picklable). The defaults are
    `RuntimeConfig()`'s, what `statrack fly` flies: an evaluation measures that tracker."""

    name: str
    checkpoint: str | None = None
    mode: str = "integer"
    path: str = DEFAULT_PATH  # auto or a word of tracker.paths.PATHS
    postprocess: str = DEFAULT_POSTPROCESS  # a key of tracker.paths.POSTPROCESS (spiking trackers only)

    def runtime(self) -> "RuntimeConfig":
        """The spiking tracker's settings (OpenCV trackers ignore them)."""
        from tracker.runtime import runtime_from_options

        return runtime_from_options(self.path, self.postprocess, self.mode)

    @property
    def label(self) -> str:
        if self.checkpoint:
            return Path(self.checkpoint).stem
        return Path(self.name).stem if Path(self.name).suffix else self.name

    def fingerprint(self) -> dict:
        """What makes two runs of this label the same tracker."""
        from tracker.factory import weights_file

        weights = weights_file(self.name, self.checkpoint)
        digest = None
        if weights is not None and weights.is_file():
            digest = hashlib.sha256(weights.read_bytes()).hexdigest()
        return {"name": self.name, "mode": self.mode, "path": self.path, "postprocess": self.postprocess,
                "weights_sha256": digest}


class ResultMismatchError(RuntimeError):
    """A finished result in the output folder was made by another tracker under the same label."""


def _atomic_write(path: Path, text: str) -> None:
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    with os.fdopen(fd, "w") as fh:
        fh.write(text)
    os.replace(tmp, path)


def result_paths(out: Path, tracker: str, sequence: str) -> tuple[Path, Path]:
    folder = out / "results" / tracker
    return folder / f"{sequence}.txt", folder / f"{sequence}.json"


def first_valid_frame(gt: np.ndarray) -> int:
    valid = np.flatnonzero(valid_boxes(gt))
    if valid.size == 0:
        raise ValueError("no frame with a ground-truth box to initialise on")
    return int(valid[0])


def track_sequence(tracker, seq: BenchmarkSequence, show_frames: bool = False) -> tuple[int, np.ndarray, list]:
    """(the frame it starts on, boxes [N, 4], each update's TrackResult) of `tracker` on `seq`,
    initialised on the first annotated frame. Frames before it hold that frame's box: the
    toolkits score nothing there."""
    start = first_valid_frame(seq.ground_truth)
    boxes = np.tile(seq.ground_truth[start], (len(seq), 1)).astype(np.float64)
    tracker.init(seq.frame(start), tuple(seq.ground_truth[start]))
    results = []
    for i in tqdm(range(start + 1, len(seq)), desc=seq.name, unit="frame", leave=False, disable=not show_frames):
        results.append(tracker.update(seq.frame(i)))
        boxes[i] = results[-1].box
    return start, boxes, results


def run_sequence(spec: TrackerSpec, seq: BenchmarkSequence, out: Path, threads: int = 0,
                 show_frames: bool = False, fingerprint: dict | None = None) -> dict:
    """Track one sequence from its first annotated frame; write and return its record.
    `threads` > 0 sets this process's torch threads first (a worker's share); 0 leaves them."""
    import torch

    from tracker.energy import EnergyMeter
    from tracker.factory import create_tracker
    from tracker.threads import set_torch_threads

    if threads:
        set_torch_threads(threads)
    tracker = create_tracker(spec.name, spec.checkpoint, spec.runtime())
    meter = EnergyMeter(tracker.model) if hasattr(tracker, "model") else contextlib.nullcontext()
    with meter:
        start, boxes, results = track_sequence(tracker, seq, show_frames)
    times = [r.timing_ms.get("total", float("nan")) for r in results]
    valid = [r.valid for r in results]
    record = {"tracker": spec.label, "sequence": seq.name, "frames": len(seq), "init_frame": start,
              "median_ms": float(np.median(times)) if times else float("nan"),
              "fps": float(1e3 / np.median(times)) if times else float("nan"),
              "invalid_outputs": int(len(valid) - sum(valid)), "times_ms": [round(t, 3) for t in times],
              "torch_threads": torch.get_num_threads(),
              "fingerprint": fingerprint if fingerprint is not None else spec.fingerprint()}
    if isinstance(meter, EnergyMeter):
        energy = meter.report()
        # The meter prices one network pass; with flip_average a tracked frame costs two.
        passes = meter.frames / len(results) if results else 1.0
        record.update(energy_mj=energy.energy_mj * passes, ann_energy_mj=energy.ann_energy_mj * passes,
                      mean_firing_rate=energy.mean_firing_rate, network_passes_per_frame=passes)
    txt, js = result_paths(out, spec.label, seq.name)
    txt.parent.mkdir(parents=True, exist_ok=True)
    _atomic_write(txt, "\n".join(",".join(f"{v:.2f}" for v in row) for row in boxes) + "\n")
    _atomic_write(js, json.dumps(record))
    return record


def _worker(args: tuple) -> dict:
    spec, seq, out, threads, fingerprint = args
    return run_sequence(spec, seq, out, threads, fingerprint=fingerprint)


def _finished(out: Path, spec: TrackerSpec, seq: BenchmarkSequence, fingerprint: dict) -> bool:
    """True if this tracker already has a result for `seq`; raises if another tracker made it."""
    js = result_paths(out, spec.label, seq.name)[1]
    if not js.exists():
        return False
    try:
        recorded = json.loads(js.read_text()).get("fingerprint")
    except (OSError, json.JSONDecodeError):
        return False  # a damaged record is redone
    if recorded != fingerprint:
        raise ResultMismatchError(
            f"{js} was made by another '{spec.label}' tracker ({recorded or 'no fingerprint: an older run'}, now "
            f"{fingerprint}); evaluate into a new --out folder or delete {js.parent}")
    return True


def run_benchmark(specs: list[TrackerSpec], sequences: list[BenchmarkSequence], out: str | Path,
                  workers: int = 1, progress: bool = True, threads: int | None = None) -> None:
    """Run every tracker on every unfinished sequence, in `workers` processes. `threads` is the
    torch thread budget of them all (tracker.threads.threads_per_worker splits it among the
    workers); None leaves this process's count as it is and gives each worker its share of the
    cores (the CPU count, without a core left free: the caller chose the workers)."""
    out = Path(out)
    fingerprints = {spec: spec.fingerprint() for spec in specs}
    todo = [(spec, seq) for spec in specs for seq in sequences if not _finished(out, spec, seq, fingerprints[spec])]
    done = len(specs) * len(sequences) - len(todo)
    if done:
        log.info("resuming: %d of %d tracker-sequence runs already finished", done, len(specs) * len(sequences))
    bar = tqdm(total=len(specs) * len(sequences), initial=done, desc="sequences", unit="seq", disable=not progress)
    t0 = time.perf_counter()
    try:
        if workers <= 1:
            for spec, seq in todo:
                run_sequence(spec, seq, out, threads or 0, show_frames=progress, fingerprint=fingerprints[spec])
                bar.update(1)
        else:
            share = threads_per_worker(threads if threads is not None else (os.cpu_count() or 1), workers)
            with ProcessPoolExecutor(max_workers=workers, mp_context=get_context("spawn")) as pool:
                futures = [pool.submit(_worker, (spec, seq, out, share, fingerprints[spec])) for spec, seq in todo]
                for future in as_completed(futures):
                    future.result()
                    bar.update(1)
    finally:
        bar.close()
    log.info("ran %d sequences in %.1f s", len(todo), time.perf_counter() - t0)


def read_results(out: str | Path, tracker: str, sequence: str) -> tuple[np.ndarray, dict]:
    txt, js = result_paths(Path(out), tracker, sequence)
    if not js.exists():
        raise FileNotFoundError(f"no finished result for {tracker} on {sequence} in {out}")
    boxes = np.loadtxt(txt, delimiter=",", ndmin=2)
    return boxes, json.loads(js.read_text())
