"""The paper's reported numbers (hardware), for side-by-side tables."""

#: Table I (Furuta): RMSE mean ± std in degrees.
TABLE1 = {
    ("composite_sine", "eic"): {"rmse_theta_deg": (11.4, 8.1), "rmse_alpha_deg": (1.6, 1.2)},
    ("composite_sine", "gpmpc"): {"rmse_theta_deg": (4.2, 2.9), "rmse_alpha_deg": (1.5, 1.1)},
    ("square_wave", "eic"): {"rmse_theta_deg": (30.4, 10.6), "rmse_alpha_deg": (3.3, 2.1)},
    ("square_wave", "gpmpc"): {"rmse_theta_deg": (11.4, 5.7), "rmse_alpha_deg": (1.5, 1.3)},
}

#: Table II (bikebot): position RMSE (m) and roll RMSE (deg), mean ± std.
TABLE2 = {
    ("straight", "eic"): {"rmse_position_m": (0.6, 0.2), "rmse_roll_deg": (2.3, 1.2)},
    ("straight", "gpmpc"): {"rmse_position_m": (0.3, 0.1), "rmse_roll_deg": (0.9, 0.5)},
    ("sinusoid", "eic"): {"rmse_position_m": (0.9, 0.5), "rmse_roll_deg": (4.1, 2.3)},
    ("sinusoid", "gpmpc"): {"rmse_position_m": (0.4, 0.3), "rmse_roll_deg": (2.0, 1.1)},
    ("circle", "eic"): {"rmse_position_m": (0.9, 0.3), "rmse_roll_deg": (2.5, 1.5)},
    ("circle", "gpmpc"): {"rmse_position_m": (0.7, 0.2), "rmse_roll_deg": (1.7, 1.1)},
}

PAPER = {"furuta": TABLE1, "bikebot": TABLE2}
