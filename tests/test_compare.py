"""The sweep table survives bad points and divides by the EIC point evaluated like the GP point."""

import json

from gpbal.compare import compare, load_results, main, table_rows


def result(controller, theta, duration=4.0, **extra):
    return {"robot": "furuta", "controller": controller, "trajectory": "CompositeSine", "mismatch": "none",
            "n_runs": 2, "n_failed": 0, "duration_s": duration, "dt": 0.02, "steady_fraction": 0.25,
            "metrics": {"rmse_theta_deg": {"mean": theta, "std": 0.1}, "rmse_alpha_deg": {"mean": 1.0, "std": 0.1}},
            "per_run": {}, **extra}


def write(root, name, content):
    (root / name).mkdir(parents=True)
    text = content if isinstance(content, str) else json.dumps(content)
    (root / name / "results.json").write_text(text)


def test_truncated_and_foreign_results_are_named_and_the_table_still_written(tmp_path, capsys):
    write(tmp_path, "0_eic", result("eic", 8.0))
    write(tmp_path, "1_gp", result("gpmpc", 4.0))
    write(tmp_path, "2_cut", json.dumps(result("gpmpc", 1.0))[:60])
    write(tmp_path, "3_other", {"loss": 0.3})
    assert main([str(tmp_path), "--no-figures", "--no-theorem1"]) == 0
    md = (tmp_path / "table.md").read_text()
    assert "2_cut/results.json: skipped, not readable JSON" in md
    assert "3_other/results.json: skipped, not a gpbal results file (no robot, controller" in md
    assert "| none | composite_sine | gpmpc | 0/2 | 4 ± 0.1 | 0.50 |" in md
    assert "2_cut/results.json" in capsys.readouterr().err


def test_missing_directory_says_so(tmp_path, capsys):
    assert main([str(tmp_path / "nope"), "--no-figures"]) == 2
    assert "nope does not exist" in capsys.readouterr().err


def test_the_eic_reference_matches_the_gp_points_settings(tmp_path):
    write(tmp_path, "a_eic_long", result("eic", 10.0, duration=8.0))
    write(tmp_path, "b_eic_short", result("eic", 8.0, duration=4.0))
    write(tmp_path, "c_gp", result("gpmpc", 4.0, duration=4.0))
    write(tmp_path, "d_gp", result("gpmpc", 5.0, duration=8.0))
    write(tmp_path, "e_gp", result("gpmpc", 5.0, duration=2.0))
    md = compare(str(tmp_path), figures=False, theorem1=False)
    notes: list[str] = []
    rows = {r["dir"]: r for r in table_rows(load_results(str(tmp_path)), str(tmp_path), notes)}
    assert rows["c_gp"]["rmse_theta_deg_vs_eic"] == 0.5  # 4 / 8, not 4 / 10 (the last in directory order)
    assert rows["d_gp"]["rmse_theta_deg_vs_eic"] == 0.5  # 5 / 10
    assert rows["e_gp"]["rmse_theta_deg_vs_eic"] is None
    assert notes == ["e_gp: no × EIC ratio: no EIC point(s) of its group match its evaluation settings "
                     "(candidates: a_eic_long, b_eic_short)"]
    assert notes[0] in md


def test_robots_outside_the_paper_get_a_table(tmp_path):
    """Cart-pole (and any robot the table has no columns for) gets its own first two RMSE metrics, not a
    KeyError."""
    metrics = {"rmse_position_m": {"mean": 0.2, "std": 0.01}, "rmse_alpha_deg": {"mean": 1.5, "std": 0.1},
               "e_ss": {"mean": 0.1, "std": 0.0}}
    write(tmp_path, "0_eic", {**result("eic", 1.0), "robot": "cartpole", "metrics": metrics})
    write(tmp_path, "1_gp", {**result("gpmpc", 1.0), "robot": "cartpole",
                             "metrics": {**metrics, "rmse_position_m": {"mean": 0.1, "std": 0.01}}})
    write(tmp_path, "2_other", {**result("eic", 1.0), "robot": "unicycle", "metrics": {"rmse_x": {"mean": 3.0}}})
    assert main([str(tmp_path), "--no-figures", "--no-theorem1"]) == 0
    md = (tmp_path / "table.md").read_text()
    assert "| mismatch | trajectory | controller | falls | rmse_position_m | × EIC | rmse_alpha_deg |" in md
    assert "| none | composite_sine | gpmpc | 0/2 | 0.1 ± 0.01 | 0.50 | 1.5 ± 0.1 | 1.00 |" in md
    assert "### unicycle" in md and "| rmse_x | × EIC | - |" in md
    assert "_metrics" not in (tmp_path / "table.csv").read_text()


def test_results_of_the_wrong_shape_are_named_and_skipped(tmp_path, capsys):
    write(tmp_path, "0_eic", result("eic", 8.0))
    write(tmp_path, "1_list", {**result("gpmpc", 4.0), "metrics": [1, 2]})
    write(tmp_path, "2_str", {**result("gpmpc", 4.0), "metrics": {"rmse_theta_deg": "low"}})
    write(tmp_path, "3_runs", {**result("gpmpc", 4.0), "n_runs": "2"})
    assert main([str(tmp_path), "--no-figures", "--no-theorem1"]) == 0
    md = (tmp_path / "table.md").read_text()
    assert "1_list/results.json: skipped, not a gpbal results file (metrics is a list, not a dict)" in md
    assert "2_str/results.json: skipped, not a gpbal results file (metrics.rmse_theta_deg is not a mapping" in md
    assert "3_runs/results.json: skipped, not a gpbal results file (n_runs is a str, not a int)" in md
    assert "1_list" in capsys.readouterr().err


def test_a_corrupt_rollouts_file_is_named_and_left_out_of_the_figures(tmp_path, capsys):
    write(tmp_path, "0_eic", result("eic", 8.0))
    write(tmp_path, "1_gp", result("gpmpc", 4.0))
    (tmp_path / "1_gp" / "rollouts.npz").write_bytes(b"PK\x03\x04 truncated")
    assert main([str(tmp_path), "--no-theorem1"]) == 0
    md = (tmp_path / "table.md").read_text()
    assert "1_gp/rollouts.npz: left out of the figures, not readable" in md
    assert "| none | composite_sine | gpmpc | 0/2 | 4 ± 0.1 | 0.50 |" in md
    assert "1_gp/rollouts.npz" in capsys.readouterr().err


def test_a_read_only_directory_is_one_line(tmp_path, capsys, monkeypatch):
    import errno

    import gpbal.compare

    write(tmp_path, "0_eic", result("eic", 8.0))

    def refuse(path, write):
        raise OSError(errno.EROFS, "Read-only file system", path)

    monkeypatch.setattr(gpbal.compare, "atomic_write", refuse)
    assert main([str(tmp_path), "--no-figures", "--no-theorem1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert err == [f"error: the file system is read-only writing {tmp_path / 'table.md'} ([Errno 30] Read-only "
                   "file system); free space or write elsewhere (hydra.run.dir, hydra.sweep.dir or paths.root_dir; "
                   "gpbal-compare writes into its directory)"]


def test_a_corrupt_stored_config_does_not_stop_the_table(tmp_path, capsys):
    write(tmp_path, "0_eic", result("eic", 8.0))
    write(tmp_path, "1_gp", result("gpmpc", 4.0))
    (tmp_path / "1_gp" / "run_config.yaml").write_text("robot: {name: [furuta\n")
    assert main([str(tmp_path), "--no-figures", "--no-theorem1"]) == 0
    assert "| none | composite_sine | gpmpc | 0/2 | 4 ± 0.1 | 0.50 |" in (tmp_path / "table.md").read_text()
    assert "1_gp: its stored config is not readable" in capsys.readouterr().err


def test_rows_of_one_controller_are_told_apart_by_what_the_sweep_varied(tmp_path):
    """A fig10a-like sweep: several GP points per group get a ``point`` column (N and the draw), sorted as the
    sweep ran them (job 10 after job 2); a table without such points has no such column."""
    write(tmp_path, "eic", result("eic", 8.0))
    for job, (n, draw) in enumerate([(50, 0), (200, 0), (50, 1)] + [(400, 1)] * 7 + [(800, 1)]):
        name = f"{job}_data.n_train={n},data.split_seed={draw}"
        write(tmp_path, name, result("gpmpc", 4.0))
        (tmp_path / name / ".hydra").mkdir()
        (tmp_path / name / ".hydra" / "overrides.yaml").write_text(
            f"- data.n_train={n}\n- data.split_seed={draw}\n- experiment=fig10a\n- eval.n_runs=2\n")
    rows = table_rows(load_results(str(tmp_path)), str(tmp_path))
    gp = [r for r in rows if r["controller"] == "gpmpc"]
    assert [r["point"] for r in gp][:3] == ["data.n_train=50 data.split_seed=0", "data.n_train=200 data.split_seed=0",
                                            "data.n_train=50 data.split_seed=1"]
    assert gp[-1]["point"] == "data.n_train=800 data.split_seed=1" and gp[-1]["dir"].startswith("10_")
    assert "| eic | — | 0/2 |" in compare(str(tmp_path), figures=False, theorem1=False)
    assert "point" not in compare(str(tmp_path / "10_data.n_train=800,data.split_seed=1"), figures=False,
                                           theorem1=False)
