"""The soak test's pass rule, applied to a flight's resource samples
(`companion.resource_sampler`, the report's `resources.samples`).

A long flight passes when nothing grows with flight time once the start-up is over: the first
minutes load the model, fill caches and allocator pools, so the reference is the sample at
`settled_s` (5 simulated minutes), not the first one. Memory may drift by `rss_growth` (5%) from
there to the end; threads and descriptors must come back to the reference count exactly (plus a
fixed slack, zero by default: during the follow the companion opens nothing and starts no
thread, so any difference is a leak). The rule is written down before a run
(docs/experiments/2026-12-18-soak.md) and `bench_soak.py` and the short test apply this code.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Mapping, Sequence


@dataclass(frozen=True)
class SoakRule:
    settled_s: float = 300.0  # the reference sample: after start-up (5 simulated minutes)
    end_s: float = 3600.0  # the sample judged against it (60 simulated minutes)
    rss_growth: float = 0.05  # at most this fraction of the reference's RSS
    thread_slack: int = 0
    fd_slack: int = 0


def _at(samples: Sequence[Mapping], t: float) -> Mapping | None:
    """The first sample at or after `t` seconds (samples are taken on the tick at each step)."""
    for s in samples:
        if s["t"] >= t - 1e-6:
            return s
    return None


def judge(samples: Sequence[Mapping], rule: SoakRule = SoakRule()) -> dict:
    """The verdict on `samples` under `rule`: each check with its figures, and `passed` (False
    also when the flight ended before `rule.end_s`: an unfinished soak proves nothing)."""
    ref, end = _at(samples, rule.settled_s), _at(samples, rule.end_s)
    out: dict = {"rule": asdict(rule), "reference": dict(ref) if ref else None, "end": dict(end) if end else None}
    if ref is None or end is None or end is ref:
        out.update(passed=False, why=f"the flight ended before {rule.end_s:g} s of samples "
                                     f"(last at {samples[-1]['t'] if samples else '-'} s)")
        return out
    checks: dict[str, dict] = {}
    if ref["rss_mb"] is None or end["rss_mb"] is None:
        checks["rss"] = {"passed": False, "why": "no RSS reading on this system"}
    else:
        growth = end["rss_mb"] / ref["rss_mb"] - 1.0
        checks["rss"] = {"reference_mb": ref["rss_mb"], "end_mb": end["rss_mb"], "growth": growth,
                         "passed": growth <= rule.rss_growth}
    for key, slack in (("threads", rule.thread_slack), ("fds", rule.fd_slack)):
        if ref[key] is None or end[key] is None:
            checks[key] = {"passed": False, "why": f"no {key} count on this system"}
            continue
        checks[key] = {"reference": ref[key], "end": end[key], "max": max(s[key] for s in samples if s[key] is not None),
                       "passed": abs(end[key] - ref[key]) <= slack}
    out["checks"] = checks
    out["passed"] = all(c["passed"] for c in checks.values())
    out["why"] = "all checks pass" if out["passed"] else "failed: " + ", ".join(k for k, c in checks.items()
                                                                                if not c["passed"])
    return out


def bytes_per_hour(samples: Sequence[Mapping]) -> float | None:
    """How fast the watched file (the recording) grew over the samples, in bytes per hour of
    mission time; None without two sizes."""
    sized = [s for s in samples if s.get("file_bytes") is not None]
    if len(sized) < 2 or sized[-1]["t"] <= sized[0]["t"]:
        return None
    return (sized[-1]["file_bytes"] - sized[0]["file_bytes"]) / (sized[-1]["t"] - sized[0]["t"]) * 3600.0
