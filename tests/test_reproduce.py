"""gpbal-reproduce: the plan of sweeps (fast) and the quick run end to end (slow, <= 15 min on 2 cores)."""

import os
import subprocess
import sys

import pytest

from gpbal.reproduce import EXPERIMENTS, main, plan


def test_plan_runs_every_experiment_as_its_sweep(tmp_path):
    steps = plan(list(EXPERIMENTS), quick=False, out=str(tmp_path), launcher="joblib", n_jobs=2)
    assert [name for name, _ in steps] == ["table1", "table2", "fig10a", "fig10a", "fig10b"]
    table1 = steps[0][1]
    assert table1[:2] == ["-m", "experiment=table1"] and f"hydra.sweep.dir={tmp_path}/table1" in table1
    assert "hydra/launcher=joblib" in table1 and "hydra.launcher.n_jobs=2" in table1
    eic = steps[3][1]  # fig10a's EIC point: a single run beside the sweep's points
    assert "-m" not in eic and "controller=eic" in eic and f"hydra.run.dir={tmp_path}/fig10a/eic" in eic
    quick = dict(plan(["fig10a"], quick=True, out=str(tmp_path), launcher="basic", n_jobs=1)[:1])
    assert "data.split_seed=0,1" in quick["fig10a"] and "eval.n_runs=2" in quick["fig10a"]
    assert not any(a.startswith("hydra/launcher") for a in quick["fig10a"])
    # the quick tables run the oracle eager (its compile took 24 of the quick run's 30 min)
    for name in ("table1", "table2"):
        argvs = [a for _, a in plan([name], quick=True, out=str(tmp_path), launcher="basic", n_jobs=1)]
        assert [a for a in argvs if "controller=oracle" in a] == \
            [a for a in argvs if "controller.mpc.execution.compile=false" in a] != []
        assert all("controller=eic,gpmpc" in a for a in argvs if "controller=oracle" not in a)


def test_dry_run_prints_the_commands(capsys, tmp_path):
    assert main(["--quick", "--dry-run", "--only", "table1", "--out", str(tmp_path)]) == 0
    assert capsys.readouterr().out.startswith("gpbal-evaluate -m experiment=table1")
    assert not os.listdir(tmp_path)


@pytest.mark.slow
def test_quick_reproduction_end_to_end(tmp_path):
    out = tmp_path / "repro"
    done = subprocess.run([sys.executable, "-m", "gpbal.reproduce", "--quick", "--out", str(out)],
                          capture_output=True, text=True, timeout=1800)
    assert done.returncode == 0, done.stderr[-2000:]
    text = (out / "REPRODUCE.md").read_text()
    assert text.startswith("# Reproduced at ") and "quick" in text
    for name in EXPERIMENTS:
        assert f"## {name}" in text and (out / name / "table.md").exists()


@pytest.mark.parametrize("quick", [False, True])
def test_every_step_composes(cfg_of, tmp_path, quick):
    """Each command's overrides name real config keys and groups (a sweep's first value stands for it)."""
    for _, argv in plan(list(EXPERIMENTS), quick=quick, out=str(tmp_path), launcher="basic", n_jobs=1):
        overrides = [a.split(",")[0] if "=" in a and "[" not in a else a
                     for a in argv if a != "-m" and not a.startswith("hydra")]
        cfg = cfg_of("evaluate", overrides)
        assert cfg.experiment == argv[argv.index(next(a for a in argv if a.startswith("experiment=")))][11:]


def test_a_launcher_without_its_plugin_is_refused_before_any_sweep(tmp_path, monkeypatch, capsys):
    import importlib.util

    from gpbal import reproduce

    real = importlib.util.find_spec
    monkeypatch.setattr(importlib.util, "find_spec",
                        lambda name, *a: None if name.startswith("hydra_plugins.hydra_joblib") else real(name, *a))
    with pytest.raises(SystemExit) as err:
        reproduce.main(["--launcher", "joblib", "--out", str(tmp_path / "out")])
    assert err.value.code == 2 and "pip install 'gpbal[sweeps]'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # refused before anything was written
