"""transfer on a tiny budget: the schedule runs end to end and its tables add up."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import pytest


@pytest.fixture(scope="module")
def sim_results(tmp_path_factory):
    """Models and policies from simulation, made through the real chain on a tiny budget."""
    from tests.helpers.rl import identify_models, train_role
    from vslearn.stages.collect import CollectConfig, collect
    from vslearn.stages.extract import ExtractConfig, extract
    from vslearn.sysid.search import CVASearch

    root = tmp_path_factory.mktemp("sim")
    collect(
        CollectConfig(out=str(root / "logs"), episodes=12, images=False, seed=3, steps=80),
        workers=1,
    )
    extract(
        ExtractConfig(source="features"),
        [root / "logs"],
        root / "features.parquet",
        executor="local",
    )
    identify_models(
        [root / "features.parquet"],
        root / "models",
        search=CVASearch(lmax=2, nmax=3),
        workers=1,
    )
    data = root / "features.parquet"
    train_role(root / "models", "passer", root / "passer", env="log", data=data, episodes=3, seed=1)
    train_role(
        root / "models", "shooter", root / "shooter", env="log", data=data, episodes=3, seed=1
    )
    return root


def run_transfer(cli, sim_results, out, *args):
    """``vslearn transfer`` of the simulation results into ``out``."""
    models, passer, shooter = (sim_results / n for n in ("models", "passer", "shooter"))
    return cli(
        "transfer",
        "--models",
        models,
        "--passer",
        passer,
        "--shooter",
        shooter,
        "--out",
        out,
        *args,
    )


def test_transfer_schedule_on_a_tiny_budget(cli, sim_results, tmp_path):
    out = tmp_path / "transfer"
    code, stdout, err = run_transfer(
        cli,
        sim_results,
        out,
        "--world",
        "real",
        "--trials",
        "12",
        "--eval-trials",
        "4",
        "--relearn-episodes",
        "2",
        "--workers",
        "1",
        "--seed",
        "4",
        "--json",
    )
    assert code == 0, err
    summary = json.loads(stdout)
    assert summary == json.loads((out / "summary.json").read_text())
    contract = "trials world pass_success shoot_success collisions pass_rate shoot_rate".split()
    for phase, trials in (("before", 12), ("after", 4)):
        assert all(k in summary[phase] for k in contract)
        assert summary[phase]["trials"] == trials
        assert summary[phase]["pass_rate"] == summary[phase]["pass_success"] / trials
    assert len(list((out / "logs").glob("*.mcap"))) == 12
    t1 = pq.read_table(out / "table1.parquet").to_pylist()
    assert {(r["world"], r["observer"], r["target"]) for r in t1} == {
        (w, o, t)
        for w in ("sim", "real")
        for o, t in [
            ("shooter", "ball"),
            ("shooter", "goal"),
            ("shooter", "passer"),
            ("passer", "ball"),
            ("passer", "shooter"),
        ]
    }
    # no --lmax/--nmax: the re-identification searches the simulation models' range
    assert summary["search"] == {"lmax": 2, "nmax": 3, "simulation": [2, 3]}
    assert all(1 <= r["l"] <= 2 and r["n"] <= 3 for r in t1 if r["world"] == "real")
    t2 = {(r["task"], r["measure"]): r for r in pq.read_table(out / "table2.parquet").to_pylist()}
    assert set(t2) == {(t, m) for t in ("pass", "shoot") for m in ("play", "own task")}
    assert t2["pass", "play"]["before"] == summary["before"]["pass_success"]
    assert t2["shoot", "play"]["after"] == summary["after"]["shoot_success"]
    assert (t2["shoot", "play"]["paper_before"], t2["shoot", "play"]["paper_after"]) == (57, 32)
    # each robot alone at its task (default: as many trials as --eval-trials), its rows
    # counted from the trials it played, before with the simulation policy
    from vslearn.rl.evaluation import run_trials

    for task, scenario, role, key in (
        ("shoot", "shoot", "shooter", "shoot_success"),
        ("pass", "pass", "passer", "pass_success"),
    ):
        own = summary["tasks"][task]
        assert own["scenario"] == scenario and own["trials"] == 4
        row = t2[task, "own task"]
        assert (row["before"], row["after"], row["after_trials"]) == (
            own["before"],
            own["after"],
            4,
        )
        for name in ("before", "after"):
            played = pq.read_table(out / "tasks" / task / name / "results.parquet").to_pylist()
            assert {r["scenario"] for r in played} == {scenario} and len(played) == 4
            assert sum(r["scored" if task == "shoot" else "passed"] for r in played) == own[name]
        again = run_trials(
            scenario, 4, seed=4 + 3, world="real", keep_rows=False, **{role: sim_results / role}
        )
        assert again[key] == own["before"]
    evaluated = pq.read_table(out / "evaluate" / "results.parquet")
    assert (
        evaluated.num_rows == 4
        and sum(evaluated.column("passed").to_pylist()) == summary["after"]["pass_success"]
    )
    for role in ("passer", "shooter"):
        policy = json.loads((out / role / "policy.json").read_text())
        assert policy["format"] == "vslearn.policy/1" and policy["role"] == role
    swap = pq.read_table(out / "model_swap.parquet").to_pylist()
    assert {(r["observer"], r["target"]) for r in swap} <= {
        ("shooter", "ball"),
        ("passer", "ball"),
        ("shooter", "passer"),
        ("passer", "shooter"),
    }
    report = (out / "report.md").read_text()
    assert "Table 1" in report and "Table 2" in report and "57/100" in report
    assert all(r["windows"] >= 1 for r in t1)
    assert "2·q·log(s)" in report and "2·q·log(s)" in (out / "table1.md").read_text()
    # the evaluations are linked, and the filmed trial of the "after" one is shown
    for folder in ("evaluate", "tasks/shoot/before", "tasks/pass/after"):
        assert f"({folder}/report.md)" in report and (out / folder / "report.md").is_file()
    assert "select/" not in report  # no --select-trials: no guard folders
    for picture in ("trial0_top.png", "trial0_passer.png", "trial0_shooter.png"):
        assert f"](evaluate/img/{picture})" in report
        assert (out / "evaluate" / "img" / picture).is_file()
    assert "comparison" not in json.loads((out / "evaluate" / "summary.json").read_text())
    # the paper's rule: a robot whose model orders did not grow goes on with its own models
    sim_n = {(r["observer"], r["target"]): r["n"] for r in t1 if r["world"] == "sim"}
    real_n = {(r["observer"], r["target"]): r["n"] for r in t1 if r["world"] == "real"}
    for role in ("passer", "shooter"):
        plan = summary["relearn"][role]
        grew = sorted(f"{o}/{t}" for (o, t), n in real_n.items() if o == role and n > sim_n[(o, t)])
        assert plan["grew"] == grew and plan["mode"] == ("rebase" if grew else "continue")
        policy = json.loads((out / role / "policy.json").read_text())
        assert policy["config"]["init_mode"] == plan["mode"]
        own = {m["key"]: m["sha256"] for m in policy["models"]}
        sim = json.loads((sim_results / role / "policy.json").read_text())
        if plan["mode"] == "continue":
            assert own == {m["key"]: m["sha256"] for m in sim["models"]}


def test_transfer_rejects_bad_folders(cli, sim_results, tmp_path):
    code, _, err = cli(
        "transfer",
        "--models",
        sim_results / "models",
        "--passer",
        sim_results / "models",
        "--shooter",
        sim_results / "shooter",
        "--out",
        tmp_path / "t",
    )
    assert code == 2 and "no policy.json" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "t").exists()


def test_transfer_selection_keeps_a_relearned_policy_only_if_it_is_significantly_better(
    cli, sim_results, tmp_path, monkeypatch
):
    """The guard decides per robot by the one-sided exact McNemar test on paired trials (same
    trial index, same start) of the robot's own task, played alone with its simulation and
    its re-learned policy; with 4 trials it warns that it has no power."""
    from scipy.stats import binomtest

    from vslearn.mcnemar import power, trials_needed

    monkeypatch.delenv("VSLEARN_QUIET", raising=False)  # the warning line is a log line
    out = tmp_path / "transfer"
    args = ["--world", "real", "--trials", "8", "--eval-trials", "3", "--relearn-episodes", "2"]
    code, stdout, err = run_transfer(
        cli,
        sim_results,
        out,
        *args,
        "--select-trials",
        "4",
        "--select-alpha",
        "0.7",
        "--workers",
        "1",
        "--json",
    )
    assert code == 0, err
    sel = json.loads(stdout)["selection"]
    assert sel["trials"] == 4 and sel["alpha"] == 0.7
    rows = {}
    for task, role, key in (
        ("pass", "passer", "pass_success"),
        ("shoot", "shooter", "shoot_success"),
    ):
        for name in ("simulation", "relearned"):
            done = json.loads((out / "select" / task / name / "summary.json").read_text())
            # alone at its own task: the other robot stands still
            assert done["trials"] == 4 and done["scenario"] == task
            assert done["agents"] == {
                role: str(out / role if name == "relearned" else sim_results / role),
                ("shooter" if role == "passer" else "passer"): "stationary",
            }
            assert sel["scores"][name][key] == done[key]
            played = pq.read_table(out / "select" / task / name / "results.parquet").to_pylist()
            rows[role, name] = sorted(played, key=lambda r: r["trial"])
            assert [r["trial"] for r in rows[role, name]] == [0, 1, 2, 3]
    played = json.loads((out / "evaluate" / "summary.json").read_text())["agents"]
    report = (out / "report.md").read_text()
    for role, key, column in (
        ("passer", "pass_success", "passed"),
        ("shooter", "shoot_success", "scored"),
    ):
        new = [r[column] for r in rows[role, "relearned"]]
        old = [r[column] for r in rows[role, "simulation"]]
        b = sum(n and not o for n, o in zip(new, old, strict=True))
        c = sum(o and not n for n, o in zip(new, old, strict=True))
        rates = (sum(old) / 4, sum(old) / 4 + 0.1, 0.7)
        p = binomtest(b, b + c, 0.5, alternative="greater").pvalue if b + c else 1.0
        decision = "relearned" if p < 0.7 else "simulation"
        assert sel["robots"][role] == {
            "task": key,
            "scenario": "pass" if role == "passer" else "shoot",
            "simulation": sum(old),
            "relearned": sum(new),
            "b": b,
            "c": c,
            "p_value": pytest.approx(p),
            "alpha": 0.7,
            "decision": decision,
            "power": {
                "gain": 0.1,
                "power": None if sum(old) / 4 > 0.9 else pytest.approx(power(4, *rates)),
                "trials_needed": None if sum(old) / 4 > 0.9 else trials_needed(0.1, rates[0], 0.7),
            },
        }
        assert sel["kept"][role] == decision
        kept = out / role if decision == "relearned" else sim_results / role
        assert str(kept) in json.dumps(played[role])
        assert f"| {role} | {key} | {sum(old)}/4 " in report
        assert f"| {b} | {c} | {p:.3g} | 0.7 | {decision} |" in report
    assert "## The guard" in report
    weak = [r for r, v in sel["robots"].items() if (v["power"]["power"] or 1) < 0.8]
    warnings = [line for line in err.splitlines() if line.startswith("transfer: warning")]
    assert len(warnings) == (1 if weak else 0)
    assert all(f"{r} at " in warnings[0] for r in weak), (weak, warnings)
    assert not weak or "--select-trials 4 is too few for power 0.8" in warnings[0]
    code, _, err = run_transfer(
        cli,
        sim_results,
        tmp_path / "bad",
        "--select-trials",
        "-1",
    )
    assert code == 2 and "--select-trials must be >= 0" in err
    code, _, err = run_transfer(cli, sim_results, tmp_path / "bad3", "--select-alpha", "1")
    assert code == 2 and "--select-alpha must be in (0, 1)" in err
    code, _, err = run_transfer(cli, sim_results, tmp_path / "bad2", "--task-trials", "-1")
    assert code == 2 and "--task-trials must be >= 0" in err


TINY = ["--world", "real", "--trials", "12", "--eval-trials", "2", "--select-trials", "0"]
TINY += ["--task-trials", "0", "--relearn-episodes", "2", "--workers", "1"]


def _train_and_transfer(cli, models, data, root, *args, **train_kw):
    """Both robots trained briefly on ``data`` with ``models`` (``--env log``), then a tiny
    ``vslearn transfer`` of them (with ``args``) into ``root / "transfer"``; its folder."""
    from tests.helpers.rl import train_role

    for role in ("passer", "shooter"):
        train_role(models, role, root / role, env="log", data=data, episodes=3, seed=1, **train_kw)
    out = root / "transfer"
    code, _, err = cli(
        "transfer", "--models", models, "--passer", root / "passer", "--shooter",
        root / "shooter", "--out", out, *TINY, *args,
    )  # fmt: skip
    assert code == 0, err
    return out


def test_transfer_carries_tile_coded_policies_through(cli, sim_results, tmp_path):
    """Tiled policies (``train --tilings``) go through the whole schedule: the warm start
    through the logged rows and the re-learning keep their tilings."""
    from vslearn.rl.policy import load_policy

    data, models = sim_results / "features.parquet", sim_results / "models"
    out = _train_and_transfer(cli, models, data, tmp_path, tilings=3)
    relearned = sorted(p.parent for p in out.rglob("policy.json"))
    assert {p.name for p in relearned} == {"passer", "shooter"}
    for folder in relearned:
        assert load_policy(folder).controller.tilings == 3, folder


def test_transfer_re_identifies_with_the_simulation_models_inputs(cli, sim_results, tmp_path):
    """Simulation models identified with ``u_turn`` give target-world models with it too, and
    the policies that read them re-learn and load."""
    from tests.helpers.rl import identify_models
    from vslearn.rl.policy import load_policy
    from vslearn.sysid.search import CVASearch

    data, models = sim_results / "features.parquet", tmp_path / "models"
    turn = ["u_v", "u_phi", "u_turn"]
    identify_models([data], models, search=CVASearch(lmax=2, nmax=3), workers=1, model_inputs=turn)
    out = _train_and_transfer(cli, models, data, tmp_path)
    real = sorted((out / "models").glob("*_*.json"))
    assert real and all(json.loads(p.read_text())["inputs"] == turn for p in real)
    for role in ("passer", "shooter"):
        assert load_policy(out / role).role == role


def test_a_robot_whose_model_order_grew_goes_on_in_the_simulation_basis(cli, sim_results, tmp_path):
    """Simulation models capped at n = 2 and a re-identification allowed n = 4: the grown
    models are rebased onto the simulation states (the policy's bins and Q read them), the
    other targets keep the simulation models."""
    from tests.helpers.rl import identify_models
    from vslearn.rl.policy import load_policy
    from vslearn.sysid.search import CVASearch

    data, models = sim_results / "features.parquet", tmp_path / "models"
    identify_models([data], models, search=CVASearch(lmax=2, nmax=2), workers=1)
    out = _train_and_transfer(cli, models, data, tmp_path, "--nmax", "4", "--json")
    summary = json.loads((out / "summary.json").read_text())
    grown = {k for plan in summary["relearn"].values() for k in plan["grew"]}
    assert grown, summary["relearn"]
    for role in ("passer", "shooter"):
        plan = summary["relearn"][role]
        assert plan["mode"] == ("rebase" if plan["grew"] else "continue")
        sim, new = load_policy(tmp_path / role), load_policy(out / role)
        for key, model in new.models.items():
            if key in plan["grew"]:
                assert model.n == plan["orders"][key]["real_n"] > sim.models[key].n
                assert model.raw["basis"]["rebased_onto"] == Path(sim.models[key].path).name
            else:
                assert model.raw == sim.models[key].raw
        for m_sim, m_new in zip(sim.controller.modules, new.controller.modules, strict=True):
            for t_sim, t_new in zip(m_sim.disc.targets, m_new.disc.targets, strict=True):
                # a rebased target's bins moved by the fit's intercept, the others' stayed
                basis = new.models[t_sim.key].raw.get("basis")
                c = 0.0 if basis is None else np.array(basis["offset"])[: t_sim.dims, None]
                np.testing.assert_allclose(t_new.edges, t_sim.edges - c, rtol=0, atol=1e-12)
    assert "basis" in (out / "report.md").read_text()


def test_the_report_notes_table_1s_units_and_links_only_the_evaluations_that_exist(tmp_path):
    from vslearn.report.markdown import TABLE1_UNITS
    from vslearn.report.transfer import write_tables

    model = {"observer": "shooter", "target": "ball", "l": 2, "n": 4, "log_det_R": 9.5}
    rows = [{"world": "sim", **model, "aic": 2100.0, "windows": 200}]
    (tmp_path / "tasks" / "pass" / "after" / "img").mkdir(parents=True)
    (tmp_path / "tasks" / "pass" / "after" / "report.md").write_text("#")
    write_tables(tmp_path, rows, {"config": {"scenario": "pass_shoot"}}, [])
    report = (tmp_path / "report.md").read_text()
    table = report.split("## Table 1: estimated dimensions")[1].split(TABLE1_UNITS)[0]
    assert "| aic | windows |" in table and "| 200 |" in table  # the note follows the table
    assert "N_w log|R| + 2λ(n)" in TABLE1_UNITS
    assert "(tasks/pass/after/report.md)" in report and "(evaluate/report.md)" not in report
    assert "![" not in report  # nothing filmed


def test_the_report_gives_the_guards_test_per_robot(tmp_path):
    from vslearn.report.transfer import write_tables

    power = {"gain": 0.1, "power": 0.93, "trials_needed": 329}
    robots = {
        "passer": dict(task="pass_success", simulation=50, relearned=62, b=15, c=3),
        "shooter": dict(task="shoot_success", simulation=30, relearned=31, b=9, c=8),
    }
    for r, p, d in zip(robots.values(), (0.003763, 0.5), ("relearned", "simulation"), strict=True):
        r.update(p_value=p, alpha=0.05, decision=d, power=power)
    selection = {"trials": 100, "alpha": 0.05, "robots": robots}
    selection["kept"] = {role: r["decision"] for role, r in robots.items()}
    write_tables(tmp_path, [], {"config": {"scenario": "pass_shoot"}, "selection": selection}, [])
    report = (tmp_path / "report.md").read_text()
    guard = report.split("## The guard")[1]
    assert "P(Binomial(b + c, 1/2) >= b) < 0.05" in guard
    assert (
        "| passer | pass_success | 50/100 (0.50) | 62/100 (0.62) | 15 | 3 | 0.00376 | 0.05 |"
        in guard
    )
    assert "relearned | 0.93 (329 trials for 0.8) |" in guard
    assert (
        "| shooter | shoot_success | 30/100 (0.30) | 31/100 (0.31) | 9 | 8 | 0.5 | 0.05 |" in guard
    )


def test_the_guard_pairs_only_runs_of_the_same_trials(tmp_path):
    import pyarrow as pa

    from vslearn.errors import VslearnError
    from vslearn.stages.transfer import paired_outcomes

    for name, trials, passed in (
        ("a", [1, 0, 2], [True, False, True]),
        ("b", [0, 2, 1], [1, 0, 0]),
    ):
        (tmp_path / name).mkdir()
        table = pa.table({"trial": trials, "passed": [bool(p) for p in passed]})
        pq.write_table(table, tmp_path / name / "results.parquet")
    runs = {n: tmp_path / n for n in ("a", "b")}
    assert paired_outcomes(runs, ("passed",)) == {
        "a": {"passed": [False, True, True]},
        "b": {"passed": [True, False, False]},
    }
    pq.write_table(
        pa.table({"trial": [0, 1], "passed": [True, True]}), tmp_path / "b" / "results.parquet"
    )
    with pytest.raises(VslearnError, match="did not play the same trials"):
        paired_outcomes(runs, ("passed",))


def test_ppo_policies_go_on_learning_in_the_target_world(cli, sim_results, tmp_path):
    """Policies of --learner ppo through the whole schedule: the 80/20 trials, the
    re-identification (Table 1), then each robot goes on learning online in the target world
    from its simulation policy, with the PPO settings it was trained with, on its own models."""
    from tests.helpers.rl import train_role
    from vslearn.rl.ppo import PPOSettings

    tiny = PPOSettings(batch_episodes=4, eval_every=1, eval_episodes=2, minibatch=32, candidates=1)
    sim = tmp_path / "sim"
    models = sim_results / "models"
    train_role(models, "passer", sim / "passer", learner="ppo", episodes=4, ppo=tiny, workers=1)
    train_role(
        models, "shooter", sim / "shooter", learner="ppo", episodes=4, ppo=tiny, workers=1,
        passer=sim / "passer",
    )  # fmt: skip
    out = tmp_path / "transfer"
    code, stdout, err = cli(
        "transfer", "--models", models, "--passer", sim / "passer", "--shooter", sim / "shooter",
        "--out", out, "--trials", "6", "--eval-trials", "3", "--relearn-episodes", "8",
        "--workers", "1", "--task-trials", "0", "--json",
    )  # fmt: skip
    assert code == 0, err
    summary = json.loads(stdout)
    for role in ("passer", "shooter"):
        plan = summary["relearn"][role]
        assert plan["learner"] == "ppo" and plan["mode"] == "continue" and plan["grew"] == []
        doc = json.loads((out / role / "policy.json").read_text())
        assert doc["learner"] == "ppo" and doc["config"]["world"] == "real"
        assert doc["config"]["env"] == "sim" and doc["training"]["episodes"]["ppo"] == 8
        assert doc["config"]["ppo"]["batch_episodes"] == 4  # the simulation policy's settings
    assert summary["after"]["trials"] == 3 and summary["before"]["trials"] == 6
