"""Learning throughput of each learner on the env and wrapper chain of td3_integral.yml.

Usage: ``PYTHONPATH=. python speed/bench_learners.py [--budget 10000] [--repeats 3]
[--only NAME ...] [--out speed/learners]``; ``--quick`` runs a small version (for the tests).

Every option trains on ``SMAArmEstimated-v0`` with ``training/hyperparams/td3_integral.yml``'s env
keywords (the ±20 % randomize box) and chain (PrecisionReward, ActionRepeat 10, ErrorIntegral,
RescaleAction), VecNormalize on the observations, and the file's hyperparameters, except the
number of envs, the training envs (``dummy``: a DummyVecEnv of the wrapped scalar envs, what
``sma-gym train`` uses for one env of this chain; ``native``: the batched vector env,
`training.sb3_vec_env.NativeVecEnv`) and ``train_freq`` / ``gradient_steps``. The replay ratio is gradient
steps per collected transition (td3_integral.yml: 8 per 8 = 1). PPO takes ppo_integral.yml's
keywords on the same chain.

Each option is built, warmed up (its ``learning_starts`` and its first updates: JIT compilation
for JAX), then timed over ``--budget`` agent steps (the agent steps of all envs together); the
repeats of the options are interleaved, so that a busy machine slows all alike, and the table
gives medians and the ratio to the first option (today's ``sma-gym train --algo td3
--hyperparams-file training/hyperparams/td3_integral.yml``) measured in this process. torch and
XLA run on one thread each. The SBX options are skipped when ``sbx`` is not installed
(``pip install -e ".[fast-rl]"``). Writes ``OUT.json`` and ``OUT.md`` (atomically).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

os.environ.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")

ROOT = Path(__file__).resolve().parents[1]
if str(ROOT) not in sys.path:
    sys.path.insert(0, str(ROOT))

from sma_gym._io import write_text  # noqa: E402

ENV_ID = "SMAArmEstimated-v0"
TD3_FILE = ROOT / "training" / "hyperparams" / "td3_integral.yml"
PPO_FILE = ROOT / "training" / "hyperparams" / "ppo_integral.yml"


@dataclass(frozen=True)
class Option:
    """One learner set-up: ``algo`` as ``sma-gym train --algo`` names it, ``n_envs`` training envs
    of kind ``vec_env``; ``train_freq`` env steps (of all envs at once) between updates of
    ``gradient_steps`` gradient steps each (None: the YAML's, for PPO its rollout)."""

    name: str
    algo: str
    n_envs: int
    vec_env: str
    train_freq: int | None = None
    gradient_steps: int | None = None

    @property
    def replay_ratio(self) -> float | None:
        """Gradient steps per collected transition (off-policy only)."""
        if self.algo.endswith("ppo"):
            return None
        return (self.gradient_steps or 8) / ((self.train_freq or 8) * self.n_envs)


OPTIONS = (
    Option("sb3-td3, 1 env (td3_integral.yml)", "td3", 1, "dummy"),
    Option("sb3-td3, 1 native env", "td3", 1, "native"),
    Option("sb3-td3, 16 envs", "td3", 16, "native", 1, 2),
    Option("sb3-sac, 16 envs", "sac", 16, "native", 1, 2),
    Option("sbx-td3, 1 env", "sbx_td3", 1, "native"),
    Option("sbx-td3, 16 envs", "sbx_td3", 16, "native", 1, 4),  # the fast16 recipe's learner
    Option("sbx-td3, 64 envs", "sbx_td3", 64, "native", 1, 8),  # the fast recipe's
    Option("sbx-sac, 16 envs", "sbx_sac", 16, "native", 1, 4),
    Option("sbx-crossq, 16 envs", "sbx_crossq", 16, "native", 1, 4),
    Option("sb3-ppo, 8 envs (ppo_integral.yml)", "ppo", 8, "native"),
)


def build(option: Option, seed: int = 0):
    """The model of ``option`` on its training envs (VecNormalize'd), as `training.train` builds it."""
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    from training.learners import learner_class
    from training.rl_common import ZooConfig, load_hyperparams, make_env
    from training.sb3_vec_env import native_vec_env

    on_policy = option.algo == "ppo"
    hp = load_hyperparams("ppo" if on_policy else "td3", ENV_ID, PPO_FILE if on_policy else TD3_FILE)
    zoo = ZooConfig.parse(hp)
    if option.vec_env == "native":
        env = native_vec_env(ENV_ID, option.n_envs, zoo.env_kwargs, zoo.env_wrapper)
    else:
        env = DummyVecEnv(
            [lambda: Monitor(make_env(ENV_ID, zoo.env_kwargs, zoo.env_wrapper))] * option.n_envs
        )
    gamma = zoo.algo_kwargs.get("gamma", 0.99)
    env = VecNormalize(env, gamma=gamma, **zoo.normalize)
    env.seed(seed)
    kwargs = zoo.sb3_kwargs(1)
    if option.train_freq is not None:
        kwargs.update(train_freq=option.train_freq, gradient_steps=option.gradient_steps)
    if option.algo in ("sac", "sbx_sac", "sbx_crossq"):
        kwargs.pop("action_noise")  # SAC and CrossQ explore by their entropy
    model = learner_class(option.algo)("MlpPolicy", env, seed=seed, device="cpu", **kwargs)
    warm = (
        int(kwargs.get("learning_starts", 0)) + 256 * option.n_envs
        if not on_policy
        else 2 * env.num_envs * hp["n_steps"]
    )
    return model, warm


def time_option(option: Option, budget: int) -> float:
    """Agent steps per second of ``option`` over ``budget`` agent steps after its warm-up."""
    model, warm = build(option)
    model.learn(warm)
    start, t0 = model.num_timesteps, time.perf_counter()
    model.learn(budget, reset_num_timesteps=False)
    rate = (model.num_timesteps - start) / (time.perf_counter() - t0)
    model.env.close()
    return rate


def available(option: Option) -> bool:
    if not option.algo.startswith("sbx_"):
        return True
    try:
        import sbx  # noqa: F401
    except ImportError:
        return False
    return True


def markdown(results: dict) -> str:
    lines = [
        f"{results['budget']} agent steps per option after its warm-up, median of {results['repeats']} "
        f"(`{results['command']}`; {results['machine']})",
        "",
        "| learner | envs | training envs | train_freq × gradient_steps | replay ratio | agent steps/s "
        "| × row 1 |",
        "|---|---|---|---|---|---|---|",
    ]
    for row in results["options"]:
        ratio = "–" if row["replay_ratio"] is None else f"{row['replay_ratio']:.3g}"
        cadence = (
            "rollout"
            if row["replay_ratio"] is None
            else f"{row['train_freq'] or 8} × {row['gradient_steps'] or 8}"
        )
        head = f"| {row['name']} | {row['n_envs']} | {row['vec_env']} | {cadence} | {ratio} |"
        if row["steps_per_s"] is None:
            lines.append(f"{head} skipped (no sbx) | – |")
            continue
        lines.append(f"{head} {row['steps_per_s']:,.0f} | {row['vs_first']:.1f} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> dict:
    parser = argparse.ArgumentParser(
        description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter, allow_abbrev=False
    )
    parser.add_argument("--budget", type=int, default=10_000, help="timed agent steps per option and repeat")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--only", nargs="+", type=int, metavar="ROW", help="rows of OPTIONS (1 = the first)")
    parser.add_argument(
        "--quick", action="store_true", help="a small run (tests): 300 steps, rows 1 and 3, once"
    )
    parser.add_argument("--out", type=Path, default=ROOT / "speed" / "learners")
    args = parser.parse_args(argv)
    if args.quick:
        args.budget, args.repeats, args.only = 300, 1, args.only or [1, 3]
    rows = args.only or list(range(1, len(OPTIONS) + 1))
    if args.budget < 1 or args.repeats < 1 or any(not 1 <= r <= len(OPTIONS) for r in rows) or rows[0] != 1:
        raise SystemExit(
            f"--budget and --repeats must be >= 1 and --only rows of 1..{len(OPTIONS)} starting with 1 "
            f"(the reference), got {args.budget}, {args.repeats}, {rows}"
        )
    import torch

    torch.set_num_threads(1)
    options = [OPTIONS[r - 1] for r in rows]
    rates: dict[str, list[float]] = {o.name: [] for o in options if available(o)}
    for _ in range(args.repeats):
        for option in options:
            if option.name in rates:
                rates[option.name].append(time_option(option, args.budget))
                print(f"  {option.name}: {rates[option.name][-1]:,.0f} agent steps/s", file=sys.stderr)
    reference = statistics.median(rates[options[0].name])
    results: dict = {
        "command": "python speed/bench_learners.py "
        + " ".join(argv if argv is not None else sys.argv[1:]),
        "machine": f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}",
        "budget": args.budget,
        "repeats": args.repeats,
        "options": [],
    }
    for option in options:
        rate = statistics.median(rates[option.name]) if option.name in rates else None
        results["options"].append({
            **asdict(option),
            "replay_ratio": option.replay_ratio,
            "steps_per_s": rate,
            "all_steps_per_s": rates.get(option.name),
            "vs_first": None if rate is None else rate / reference,
        })  # fmt: skip
    text = markdown(results)
    write_text(args.out.with_suffix(".json"), json.dumps(results, indent=2) + "\n")
    write_text(args.out.with_suffix(".md"), text)
    print(text, end="")
    return results


if __name__ == "__main__":
    main()
