"""The ``sma-gym`` command line as a newcomer meets it: one-line errors with exit status 2, no
prefix abbreviations, run folders accepted by ``evaluate``, progress while it runs."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from training import cli, demo
from training.cli import UsageError, build_parser, main
from training.evaluate import policy_folder

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "training" / "policies" / "ppo_ekfui"


def run_main(argv, capsys) -> tuple[int, list[str]]:
    """main(argv) → (exit status, stderr lines), whether it returns or exits."""
    try:
        code = main([str(a) for a in argv])
    except SystemExit as exc:
        code = exc.code
    return code, capsys.readouterr().err.strip().splitlines()


@pytest.mark.parametrize(
    ("argv", "command", "says"),
    [
        (["evaluate", "/nonexistent"], "evaluate", "/nonexistent: no such folder"),
        (
            ["evaluate", "td3"],
            "evaluate",
            "td3: no such folder, nor a shipped policy; expected a policy folder, a run folder of sma-gym "
            "train or one of ppo_ekfui, td3_ekfui, td3_integral_ekfui",
        ),
        (["evaluate", ROOT / "docs"], "evaluate", "neither a policy folder"),
        (["evaluate", POLICY, "--scenario", "foo"], "evaluate", "unknown scenario 'foo'"),
        (["evaluate", POLICY, "--scenario", ","], "evaluate", "unknown scenario ','"),
        (["evaluate", POLICY, "--compare", "lqq"], "evaluate", "unknown --compare controller 'lqq'"),
        (["evaluate", POLICY, "--scale", "2"], "evaluate", "argument --scale: expected a number in (0, 1]"),
        (["evaluate", POLICY, "--seed", "-1"], "evaluate", "argument --seed: expected an integer >= 0"),
        (["demo", "--task", "step"], "demo", "argument --task: invalid choice: 'step'"),
        (["benchmark", "--scenario", "stairs"], "benchmark", "unknown scenario 'stairs'; expected some of"),
        (["benchmark", "--controller", "lqq"], "benchmark", "unknown controller 'lqq'; expected some of"),
        (["benchmark", "--scale", "0"], "benchmark", "argument --scale: expected a number in (0, 1]"),
        (["benchmark", "--seed", "1.5"], "benchmark", "argument --seed: expected an integer >= 0"),
        (["benchmark", "--jobs", "0"], "benchmark", "--jobs must be an integer >= 1, got 0"),
        (["reproduce", "--seed", "-2"], "reproduce", "argument --seed: expected an integer >= 0"),
        (["train", "--algo", "ppo", "--resume", "--force"], "train", "not allowed with argument"),
    ],
)
def test_every_mistake_is_one_error_line_with_status_2(argv, command, says, capsys):
    code, err = run_main(argv, capsys)
    assert code == 2
    assert err[-1].startswith(f"sma-gym {command}: error: ") and says in err[-1], err
    assert not any("Traceback" in line for line in err)


@pytest.mark.parametrize(
    ("argv", "command"),
    [
        (["demo", "--se", "3"], "demo"),
        (["evaluate", POLICY, "--bogus"], "evaluate"),
        (["--plain", "demo"], "demo"),
    ],
)
def test_unknown_or_abbreviated_flags_show_the_subcommands_usage(argv, command, capsys):
    code, err = run_main(argv, capsys)
    assert code == 2
    assert err[0].startswith(f"usage: sma-gym {command} ")
    assert err[-1].startswith(f"sma-gym {command}: error: unrecognized arguments")


def test_no_parser_abbreviates():
    parser = build_parser()
    subparsers = parser._subparsers._group_actions[0].choices.values()
    assert not parser.allow_abbrev and not any(p.allow_abbrev for p in subparsers)


def test_genuine_bugs_keep_their_traceback(monkeypatch):
    def broken(args):
        raise RuntimeError("a bug")

    monkeypatch.setattr(demo, "run", broken)
    with pytest.raises(RuntimeError, match="a bug"):
        main(["demo"])


def test_console_script_prints_one_line_and_exits_2():
    out = subprocess.run(
        [sys.executable, "-m", "training.cli", "evaluate", "/nonexistent"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert out.returncode == 2
    (line,) = out.stderr.splitlines()
    assert line.startswith("sma-gym evaluate: error: /nonexistent: no such folder, nor a shipped policy")


def test_help_says_where_outputs_go():
    text = " ".join(build_parser().format_help().split())
    assert "under the current directory" in text and "results/benchmark/" in text and "runs/" in text


def test_names_picks_known_names_in_order():
    assert cli.names(None, ("a", "b"), "thing") == ["a", "b"]
    assert cli.names(" b, a ", ("a", "b"), "thing") == ["b", "a"]
    with pytest.raises(UsageError, match="unknown thing 'c'; expected some of a, b"):
        cli.names("a,c", ("a", "b"), "thing")


def test_policy_folder_accepts_policy_folders_and_run_folders(tmp_path):
    assert policy_folder(POLICY) == (POLICY, "ppo_ekfui")
    assert policy_folder(POLICY / "policy.json") == (POLICY, "ppo_ekfui")
    run = tmp_path / "my-run"
    shutil.copytree(POLICY, run / "best")
    assert policy_folder(run) == (run / "best", "my-run")
    (run / "best" / "vecnormalize.pkl").unlink()
    with pytest.raises(UsageError, match=r"lacks vecnormalize\.pkl"):
        policy_folder(run)
    (run / "best" / "policy.json").write_text("{not json")
    with pytest.raises(UsageError, match="is not a policy spec"):
        policy_folder(run)


def test_policy_folder_finds_a_shipped_policy_by_name(tmp_path, monkeypatch):
    """A shipped policy's name, or its benchmark label, where no such folder exists here."""
    monkeypatch.chdir(tmp_path)
    shipped = ROOT / "training" / "policies" / "td3_ekfui"
    assert policy_folder(Path("td3_ekfui")) == (shipped, "td3_ekfui")
    assert policy_folder(Path("rl-td3_ekfui")) == (shipped, "td3_ekfui")
    (tmp_path / "td3_ekfui").mkdir()  # a folder of that name here wins, and holds no policy
    with pytest.raises(UsageError, match="neither a policy folder"):
        policy_folder(Path("td3_ekfui"))


def test_evaluate_a_shipped_policy_by_name(tmp_path, monkeypatch, capsys):
    pytest.importorskip("stable_baselines3")
    monkeypatch.chdir(tmp_path)
    assert main(["evaluate", "td3_ekfui", "--scenario", "step-up", "--scale", "0.1"]) == 0
    out = capsys.readouterr().out
    shipped = ROOT / "training" / "policies" / "td3_ekfui" / "policy.json"
    assert out.startswith(f"policy: {shipped} (td3, ")
    assert "| step-up | rl-td3_ekfui |" in out


def test_evaluate_a_run_folder_shows_the_file_and_its_progress(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    run = tmp_path / "my-run"
    shutil.copytree(POLICY, run / "best")
    assert main(["evaluate", str(run), "--scenario", "step-up,sine", "--scale", "0.1"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith(f"policy: {run / 'best' / 'policy.json'} (ppo, ")
    progress = [line for line in out if line.startswith("[")]
    assert [line.split()[:4] for line in progress] == [
        ["[1/2]", "rl-my-run", "on", "step-up"],
        ["[2/2]", "rl-my-run", "on", "sine"],
    ]
    assert "| step-up | rl-my-run |" in "\n".join(out)


def test_evaluate_compare_puts_classic_controllers_beside_the_policy(tmp_path, capsys):
    """``--compare lqr`` adds the benchmark's own LQR rows; ``--out`` writes the tables."""
    pytest.importorskip("stable_baselines3")
    from training.benchmark import Job, run_benchmark

    argv = ["evaluate", str(POLICY), "--scenario", "step-up", "--scale", "0.1", "--compare", "lqr"]
    assert main([*argv, "--out", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "and 1 runs of lqr beside it" in out
    assert "| step-up | rl-ppo_ekfui |" in out and "| step-up | lqr |" in out
    rows = {r["controller"]: r["metrics"] for r in json.loads((tmp_path / "results.json").read_text())}
    ((_, lqr, _),) = run_benchmark([Job("lqr", "step-up", 0, 0.1)], workers=1, progress=str)
    assert rows["lqr"]["rmse_deg"] == lqr["rmse_deg"] and rows["lqr"]["energy_J"] == lqr["energy_J"]
    assert (tmp_path / "step-up.png").stat().st_size > 0
    code, err = run_main([*argv[:-1], "pid,lqg"], capsys)
    assert code == 2 and "unknown --compare controller 'lqg'" in err[-1]


def test_demo_prints_its_episode_and_writes_the_plot(tmp_path, capsys):
    """Bang-bang on the ``hold`` task: 50 s of 10 ms steps, the angle held near the reference."""
    assert main(["demo", "--task", "hold", "--out", str(tmp_path)]) == 0
    first, summary, plot = capsys.readouterr().out.splitlines()
    assert first.startswith("SMAArm-v0, task 'hold', seed 0: 5000 steps, return ")
    rmse, peak = float(summary.split()[2]), float(summary.split()[6])
    assert 0 < rmse < 0.5 and 20.0 < peak < 120.0
    assert (tmp_path / "demo_episode.png").read_bytes()[:4] == b"\x89PNG"
    assert plot.endswith("demo_episode.png")


def test_evaluate_plain_summarises_episodes_of_the_envs_own_task(tmp_path, capsys):
    pytest.importorskip("stable_baselines3")
    argv = ["evaluate", str(POLICY), "--plain", "--task", "hold", "--seeds", "0", "--out", str(tmp_path)]
    assert main(argv) == 0
    assert f"{POLICY} on task 'hold':" in capsys.readouterr().out
    header, row = (tmp_path / "evaluation.csv").read_text().splitlines()
    values = dict(zip(header.split(","), row.split(","), strict=True))
    assert values["seed"] == "0" and values["steps"] == "5000" and values["over_temperature"] == "False"
    assert 0 < float(values["rmse_deg"]) < 45.0 and float(values["energy_J"]) > 0
