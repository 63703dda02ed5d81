"""Audit: fuzzed actions through the env and ``fly_batch``, ill-typed input, and the CLI's bad-input exits.

    python examples/audit_inputs.py [--actions 10000] [--duration 5] [--scenario realistic]

Prints, for ``--actions`` random actions (uniform in [-1, 1], corners, and finite values far outside the box, which
are clipped), flown through ``env.step`` and through ``fly_batch``: how many rewards were non-finite, how many
flights ended non-finite without being flagged as crashed, how many flagged flights had no reason, and whether
the env and the batch agree. Then ill-typed inputs (NaN, inf, strings, wrong shapes, objects): every one must
raise a typed ``QuadMPCError`` (or ``gymnasium``'s own error for a reset-less step), never another exception.
Then a list of bad ``quadmpc`` invocations: each must exit 2 with one line on stderr.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import time
from typing import Any

import numpy as np


def fuzz(n: int, duration: float, scenario: str | None) -> dict[str, Any]:
    import gymnasium as gym

    import quadmpc_env
    from quadmpc_env import fly_batch

    rng = np.random.default_rng(0)
    a = rng.uniform(-1, 1, (n, 28))
    a[: n // 10] = rng.choice([-1.0, 1.0], (n // 10, 28))  # corners
    far = slice(n // 10, n // 5)
    a[far] = rng.uniform(-1e6, 1e6, a[far].shape)  # finite, far outside: clipped
    kwargs: dict[str, Any] = {"trajectory": "spiral", "duration": duration}
    if scenario:
        kwargs["scenario"] = scenario
    env = gym.make("quadmpc_env:QuadMPCTune-v0", **kwargs)
    env.reset(seed=0)
    t0 = time.perf_counter()
    rewards = np.empty(n)
    env_flags = np.empty(n, dtype=bool)
    no_reason = 0
    for i in range(n):
        _, r, _, _, info = env.step(a[i])
        rewards[i] = r
        env_flags[i] = bool(info["crashed"])
        no_reason += int(info["crashed"] and not info.get("crash_reason"))
    env_s = time.perf_counter() - t0
    t0 = time.perf_counter()
    res = fly_batch(np.clip(a, -1, 1), "spiral", duration=duration, **({"scenario": scenario} if scenario else {}))
    batch_s = time.perf_counter() - t0
    fit = res.fitness
    unflagged = sum(1 for i in range(n) if not res.crashed[i] and not np.isfinite(res.metrics(i).get("rmse", np.nan)))
    return {
        "actions": n, "non_finite_rewards": int((~np.isfinite(rewards)).sum()),
        "non_finite_batch_fitness": int((~np.isfinite(fit)).sum()), "unflagged_divergences": unflagged,
        "crashes_without_reason": no_reason, "crashed": int(env_flags.sum()),
        "env_equals_batch": bool(np.array_equal(-rewards, fit) and np.array_equal(env_flags, res.crashed)),
        "env_s": round(env_s, 1), "batch_s": round(batch_s, 1), "quadmpc": quadmpc_env.__version__,
    }  # fmt: skip


def typed_errors() -> dict[str, Any]:
    import gymnasium as gym

    from quadmpc_env import fly, fly_batch
    from quadmpc_env.errors import QuadMPCError

    env = gym.make("quadmpc_env:QuadMPCTune-v0", trajectory="spiral", duration=1.0)
    env.reset(seed=0)
    good = np.zeros(28)
    bad_actions: list[Any] = [
        np.full(28, np.nan), np.full(28, np.inf), np.r_[good[:27], np.nan], "abc", None, np.zeros(27), np.zeros(29),
        np.zeros((2, 28, 1)), [object()] * 28, {"a": 1}, np.array(["x"] * 28), complex(1, 2),
        np.zeros(28, dtype=complex),
    ]  # fmt: skip
    calls = [("env.step", env.step), ("fly", lambda x: fly(x, "spiral", duration=1.0)),
             ("fly_batch", lambda x: fly_batch(np.atleast_2d(np.asarray(x)) if isinstance(x, np.ndarray) else x,
                                               "spiral", duration=1.0))]  # fmt: skip
    typed, other = 0, []
    for name, call in calls:
        for x in bad_actions:
            try:
                call(x)
                other.append(f"{name}({_short(x)}): accepted")
            except QuadMPCError:
                typed += 1
            except Exception as exc:
                other.append(f"{name}({_short(x)}): {type(exc).__name__}: {exc}")
    for bad_kw in ({"duration": -1}, {"duration": "x"}, {"dt": 0}, {"trajectory": "nope"}, {"scenario": "stormy"},
                   {"controller": "x"}, {"sample_period": 0.015}):  # fmt: skip
        try:
            gym.make("quadmpc_env:QuadMPCTune-v0", **{"trajectory": "spiral", **bad_kw}).reset(seed=0)
            other.append(f"gym.make({bad_kw}): accepted")
        except QuadMPCError:
            typed += 1
        except Exception as exc:
            other.append(f"gym.make({bad_kw}): {type(exc).__name__}: {exc}")
    return {"typed": typed, "untyped_or_accepted": other}


def _short(x: Any) -> str:
    return type(x).__name__ + (str(getattr(x, "shape", "")) if hasattr(x, "shape") else "")


#: Bad invocations (split on spaces).
CLI_CASES: tuple[str, ...] = (
    "tune --tuner nope --budget 10 --out /tmp/audit/a.json",
    "tune --tuner pso --budget 0 --out /tmp/audit/a.json",
    "tune --tuner pso --budget 10 --trajectory nope --out /tmp/audit/a.json",
    "tune --tuner pso --budget 10 --duration -1 --out /tmp/audit/a.json",
    "tune --tuner pso --budget 10 --out /tmp/audit/a.png",
    "tune --tuner pso --budget 10 --out /etc/hostname/a.json",  # a parent that is a file
    "tune --tuner pso --budget 10 --scenario stormy --out /tmp/audit/a.json",
    "tune --tuner pso --budget 10 --aggregate median --out /tmp/audit/a.json",
    "tune --tuner pso --budget 10 --objective sed,nope --out /tmp/audit/a.json",
    "fly --trajectory nope",
    "fly --params /nonexistent.json",
    "fly --scenario stormy",
    "leaderboard --tuners nope --budget 10 --seeds 1 --out /tmp/audit/lb",
    "leaderboard --tuners random --budget 10 --seeds 1 --scenario stormy --out /tmp/audit/lb",
    "reproduce --runs 0 --out /tmp/audit/rp",
    "study /nonexistent.toml --out /tmp/audit/st",
)


def cli_cases() -> list[dict[str, Any]]:
    out = []
    for case in CLI_CASES:
        argv = case.split()
        p = subprocess.run([sys.executable, "-m", "tuners.cli", *argv], capture_output=True, text=True, timeout=300)
        lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
        out.append({"argv": " ".join(argv), "exit": p.returncode, "stderr_lines": len(lines),
                    "first": lines[-1][:160] if lines else ""})  # fmt: skip
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    p.add_argument("--actions", type=int, default=10_000)
    p.add_argument("--duration", type=float, default=5.0, help="flight length [s] (short: the audit is about inputs)")
    p.add_argument("--scenario", default=None, help="fly the fuzzed actions under this scenario too")
    args = p.parse_args()
    ok = True
    for sc in (None, args.scenario) if args.scenario else (None,):
        r = fuzz(args.actions, args.duration, sc)
        print(f"fuzz ({sc or 'ideal'}):", r)
        ok &= r["non_finite_rewards"] == r["non_finite_batch_fitness"] == r["unflagged_divergences"] == 0
        ok &= r["crashes_without_reason"] == 0 and r["env_equals_batch"]
    t = typed_errors()
    print(f"ill-typed input: {t['typed']} typed errors; others: {t['untyped_or_accepted'] or 'none'}")
    ok &= not t["untyped_or_accepted"]
    for c in cli_cases():
        good = c["exit"] == 2 and c["stderr_lines"] == 1
        ok &= good
        mark = "ok " if good else "BAD"
        print(f"  {mark} exit {c['exit']}, {c['stderr_lines']} line(s): quadmpc {c['argv']}  ->  {c['first']}")
    print("audit:", "all clean" if ok else "FINDINGS above")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
