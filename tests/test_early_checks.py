"""Config mistakes that only the library knows fail before the heavy stack (torch included), naming the value;
disk errors are one line."""

import errno
import os
import subprocess
import sys

import pytest

from gpbal.cli import exit_on_user_error
from gpbal.config.schema import validate
from gpbal.pipeline.precheck import check_buildable

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("overrides, message", [
    (["+robot.params.m_p=-1"], r"robot.params.m_p must be finite and >= 0, got -1.0"),
    (["robot.mismatch=bogus"], r"robot.mismatch='bogus' unknown for furuta"),
    (["robot.x0_std=[0.1,0.1]"], r"robot.x0_std has 2 entries; furuta needs 2m\+2n = 4"),
    (["trajectory=circle"], r"trajectory Circle has m=2 but robot 'furuta' has m=1"),
    (["controller=gpmpc", "controller.mpc.horizon=0"], r"controller.mpc: .*horizon must be an integer >= 1"),
    (["robot.mismatch=vendor_gap", "robot.gap=1e9"],
     r"robot.gap=1e\+09 is outside the range of mismatch=vendor_gap's gap, \[0, 2.64\]"),
    (["sim=hardware", "sim.encoder.noise_std=[0.1]"], r"noise_std needs 2 entries"),
    (["gp.frame=heading"], r"gp.frame='heading' is not available for robot 'furuta'"),
])
def test_values_the_library_checks_fail_before_any_work(cfg_of, overrides, message):
    cfg = cfg_of("evaluate", ["logger=none", *overrides])
    validate(cfg)
    with pytest.raises(ValueError, match=message):
        check_buildable(cfg)


def test_the_gp_cache_directory_is_checked_before_any_work(cfg_of, tmp_path):
    (tmp_path / "file").write_text("")
    with pytest.raises(ValueError, match=r"paths.cache_dir=.*file is a file, not a directory"):
        check_buildable(cfg_of("evaluate", ["controller=gpmpc", f"paths.cache_dir={tmp_path / 'file'}"]))
    with pytest.raises(ValueError, match=r"output directory /proc/gpbal-cache is not writable"):
        check_buildable(cfg_of("train", ["gp.hypers=fixed", "paths.cache_dir=/proc/gpbal-cache"]))
    check_buildable(cfg_of("evaluate", ["paths.cache_dir=/proc/gpbal-cache"]))  # EIC: no GP cache used


@pytest.mark.parametrize("code, why", [(errno.ENOSPC, "the disk is full"),
                                       (errno.EROFS, "the file system is read-only")])
def test_disk_errors_are_one_line(code, why):
    def run():
        raise OSError(code, os.strerror(code), "/data/run/results.json")

    with pytest.raises(SystemExit) as exc:
        exit_on_user_error(run)
    assert str(exc.value).startswith(f"error: {why} writing /data/run/results.json ([Errno {code}]")
    with pytest.raises(SystemExit, match=f"error: {why} writing into /data/run "):
        exit_on_user_error(lambda: (_ for _ in ()).throw(OSError(code, os.strerror(code))), "/data/run")
    with pytest.raises(FileNotFoundError):  # not a disk condition: a bug, shown with its traceback
        exit_on_user_error(lambda: open("/nonexistent/x"))


@pytest.mark.parametrize("script, args, message", [
    ("evaluate.py", ["controller=gpmpc", "controller.mpc.horizon=0"], "error: controller.mpc: "),
    ("train.py", ["robot.mismatch=vendor_gap", "robot.gap=1e9"], "error: robot.gap=1e+09 is outside the range"),
    ("evaluate.py", ["robot=bikebot", "trajectory=composite_sine"], "error: trajectory CompositeSine has m=1"),
])
def test_library_value_errors_come_before_the_heavy_imports(tmp_path, script, args, message):
    """Not even torch or numpy loads for these checks (nor GPyTorch, Lightning, wandb, matplotlib)."""
    from test_inputs import BLOCK_HEAVY

    env = {**os.environ, "GPBAL_TEST_BLOCKED": "torch numpy gpytorch pytorch_lightning lightning wandb matplotlib"}
    out = subprocess.run([sys.executable, "-c", BLOCK_HEAVY, os.path.join(ROOT, script), *args,
                          f"hydra.run.dir={tmp_path}", "logger=none"],
                         cwd=tmp_path, capture_output=True, text=True, timeout=120, env=env)
    assert out.returncode == 1 and out.stderr.strip().splitlines()[-1].startswith(message), out.stderr


#: (config, overrides, the error's start or None for a good config): one per torch-free check
TORCH_FREE_CASES = [
    ("evaluate", ["+robot.params.l_pp=0.3"], "robot.params has an unknown key for furuta"),
    ("train", ["robot.mismatch=bogus"], "robot.mismatch='bogus' unknown for furuta"),
    ("evaluate", ["robot=cartpole", "robot.mismatch=vendor_gap", "robot.gap=1e9"], "robot.gap=1e+09 is outside"),
    ("evaluate", ["+robot.plant.bogus=1"], "robot.plant has unknown key(s) ['bogus'] for furuta"),
    ("evaluate", ["robot.mismatch=paper_rig", "+robot.plant.dist_tau=0"], "robot.plant.dist_tau must be > 0"),
    ("evaluate", ["robot=bikebot", "robot.x0_std=[0,0,0,0]"], "robot.x0_std has 4 entries; bikebot needs"),
    ("evaluate", ["trajectory=circle", "trajectory.radius=-1"], "trajectory: trajectory.radius must be > 0"),
    ("evaluate", ["+trajectory.a3=1"], "trajectory: CompositeSine() got an unexpected keyword argument 'a3'"),
    ("evaluate", ["controller=gpmpc", "+robot.mpc.solver.gradient=newton"], "robot.mpc.solver: solver.gradient"),
    ("evaluate", ["controller=gpmpc", "controller.mpc.q1=[1.0]"], "controller.q1 / q3 need 2m = 2 entries"),
    ("evaluate", ["robot=bikebot", "controller=gpmpc", "robot.mpc.q_alpha=[1.0]"], "controller.q2 / q_alpha need 2n"),
    ("evaluate", ["sim=hardware", "sim.encoder.noise_std=[0.1]"], "sensor noise_std needs 2 entries >= 0"),
    ("evaluate", ["gp.frame=heading"], "gp.frame='heading' is not available for robot 'furuta'; use 'none'"),
    ("train", ["robot.gp_inputs=[alpha,bogus]"], "robot.gp_inputs names unknown column(s) ['bogus']; the data has"),
    ("train", ["robot=bikebot", "data.collector.speed_period=[1,2]"], "data.collector: data.collector.speed_period"),
    ("train", ["data.collector.n_swings=0"], "data.collector: data.collector.n_swings must be > 0"),
    ("train", ["robot=bikebot", "data.collector.x0_std=[0.1]"], "data.collector: data.collector.x0_std needs 6"),
    ("train", ["+data.collector.position_noise_std=[0.1]"], "data.collector: sensor noise_std needs 2 entries"),
    ("train", ["data.path=/nonexistent/dataset.npz"], "data.path=/nonexistent/dataset.npz does not exist"),
    ("evaluate", ["controller=gpmpc", "checkpoint=/nonexistent/gp.ckpt"], "checkpoint=/nonexistent/gp.ckpt does not"),
    ("train", ["robot=furuta", "robot.mismatch=paper_rig"], None),
    ("evaluate", ["robot=bikebot", "controller=gpmpc", "sim=paper_rig_bikebot"], None),
    ("evaluate", ["robot=cartpole", "robot.mismatch=hardware", "robot.gap=0.5"], None),
]

_CHECK_WITHOUT_TORCH = """
import json, sys
from hydra import compose, initialize_config_dir
from gpbal.config.schema import register_configs, validate
from gpbal.config.seeds import resolve_seeds
from gpbal.pipeline.precheck import check_buildable

register_configs()
errors = []
with initialize_config_dir(config_dir=sys.argv[1], version_base="1.3"):
    for name, overrides, _ in json.loads(sys.argv[2]):
        cfg = compose(name, overrides=["logger=none", "paths.cache_dir=" + sys.argv[3], *overrides])
        resolve_seeds(cfg)
        validate(cfg)
        try:
            check_buildable(cfg)
            errors.append(None)
        except ValueError as err:
            errors.append(str(err))
print(json.dumps({"errors": errors, "loaded": sorted({"torch", "numpy"} & set(sys.modules))}))
"""


def test_the_value_checks_import_no_torch(tmp_path):
    """Every torch-free check gives the library's own error, and neither torch nor numpy loads for it."""
    import json

    out = subprocess.run([sys.executable, "-c", _CHECK_WITHOUT_TORCH, os.path.join(ROOT, "conf"),
                          json.dumps(TORCH_FREE_CASES), str(tmp_path)],
                         capture_output=True, text=True, timeout=120, env={**os.environ, "PYTHONPATH": ROOT})
    assert out.returncode == 0, out.stderr
    result = json.loads(out.stdout.strip().splitlines()[-1])
    assert result["loaded"] == []
    for (name, overrides, message), error in zip(TORCH_FREE_CASES, result["errors"], strict=True):
        if message is None:
            assert error is None, (name, overrides, error)
        else:
            assert error is not None and error.startswith(message), (name, overrides, error)


def test_each_torch_free_class_is_a_base_of_its_library_class():
    """:data:`TORCH_FREE` maps a class to a base of it (one definition of its parameters), and each robot's
    torch-free definition is the one its class uses."""
    from gpbal.pipeline.precheck import TORCH_FREE, _import
    from gpbal.robots import ROBOTS, make_robot, robot_definition

    for target, light in TORCH_FREE.items():
        if light is not None:
            assert issubclass(_import(target), _import(light)), target
    for name in ROBOTS:
        robot, definition = make_robot(name), robot_definition(name)
        assert (robot.name, robot.m, robot.n, type(robot.params)) == (name, definition.m, definition.n,
                                                                        definition.params)
        assert robot.spec == definition.spec
        for frame in definition.frames:
            robot.input_frame(frame)
        for frame in {"none", "heading"} - set(definition.frames):
            with pytest.raises(ValueError) as exc:
                robot.input_frame(frame)
            with pytest.raises(ValueError, match=str(exc.value).replace(".", r"\.").replace("(", r"\(")):
                definition.check_frame(frame)


def test_a_failed_atomic_write_names_the_file_not_its_temporary(tmp_path, monkeypatch):
    import tempfile

    from gpbal.io import write_json

    def full(dir, prefix, suffix):
        raise OSError(errno.ENOSPC, "No space left on device", os.path.join(dir, prefix + "x" + suffix))

    monkeypatch.setattr(tempfile, "mkstemp", full)
    with pytest.raises(OSError) as exc:
        write_json(str(tmp_path / "results.json"), {})
    assert exc.value.errno == errno.ENOSPC and exc.value.filename == str(tmp_path / "results.json")
