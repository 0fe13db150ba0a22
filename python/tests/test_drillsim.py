"""Tests of the drillsim Python package against the drillsim command line (the same library).

The command line binary is target/release/drillsim of this repository (built by `cargo build
--release` or `cargo test --release`; CARGO_TARGET_DIR and DRILLSIM_BIN are honoured). Numbers
are compared exactly: JSON and CSV hold shortest round-trip decimal forms, which parse back to
the same doubles.
"""

import _thread
import csv
import gc
import json
import os
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

import drillsim

REPO = Path(__file__).resolve().parents[2]


def cli_binary() -> Path:
    if os.environ.get("DRILLSIM_BIN"):
        return Path(os.environ["DRILLSIM_BIN"])
    target = Path(os.environ.get("CARGO_TARGET_DIR", REPO / "target"))
    if not target.is_absolute():
        target = REPO / target
    return target / "release" / "drillsim"


def cli(*args, check=True):
    exe = cli_binary()
    if not exe.exists():
        pytest.fail(f"{exe} is missing: run `cargo build --release` first")
    p = subprocess.run([str(exe), *map(str, args)], capture_output=True, text=True)
    if check and p.returncode != 0:
        raise AssertionError(f"drillsim {' '.join(map(str, args))} failed:\n{p.stderr}")
    return p


def read_csv_columns(path: Path):
    with open(path, newline="") as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    return {name: np.array([float(r[j]) for r in body]) for j, name in enumerate(header)}


# ------------------------------------------------------------------------------------------
# The paper case: the same numbers as the command line, to the last bit


def test_paper_case_window_metrics_and_series_equal_the_cli(tmp_path):
    out = tmp_path / "cli"
    cli("run", "--out", out)
    expected = json.loads((out / "summary.json").read_text())
    r = drillsim.run(drillsim.Case.builtin())
    # Window metrics (the paper's verdict among them) equal to the last bit.
    assert r.summary["windows"] == expected["windows"]
    assert r.summary["windows"][0]["stick_slip"] is True
    assert r.stick_slip
    # The whole summary.json but the wall-clock time.
    assert set(r.summary) == set(expected)
    for key in set(expected) - {"wall_time_s"}:
        assert r.summary[key] == expected[key], key
    # Every channel of timeseries.csv, value for value.
    series = read_csv_columns(out / "timeseries.csv")
    assert list(series) == r.columns
    for name, col in series.items():
        np.testing.assert_array_equal(r[name], col, err_msg=name)


# ------------------------------------------------------------------------------------------
# Cases and their errors

CASE_TEXT = (REPO / "examples" / "qiu-yang-2013" / "stick-slip-15.toml").read_text()


def line_of(text: str, needle: str) -> int:
    for k, line in enumerate(text.splitlines(), start=1):
        if needle in line:
            return k
    raise AssertionError(needle)


def test_bad_case_raises_case_error_naming_field_value_rule_and_line(tmp_path):
    bad = CASE_TEXT.replace("hook_load_ratio = 0.6", "hook_load_ratio = 1.5")
    assert bad != CASE_TEXT
    path = tmp_path / "bad.toml"
    path.write_text(bad)
    for source in (path, str(path), bad):
        with pytest.raises(drillsim.CaseError) as info:
            drillsim.Case.from_toml(source)
        e = info.value
        assert isinstance(e, ValueError)
        assert e.field == "operation.hook_load_ratio"
        assert e.value == "1.5"
        assert e.line == line_of(bad, "hook_load_ratio = 1.5")
        assert e.rule and "1" in e.rule
        assert "operation.hook_load_ratio" in str(e) and f"line {e.line}" in str(e)
        # The command line's message for the same file is the same text.
    p = cli("run", path, "--out", tmp_path / "o", check=False)
    assert p.returncode == 2
    assert "operation.hook_load_ratio" in p.stderr and f"line {e.line}" in p.stderr


def test_a_missing_case_file_is_file_not_found(tmp_path):
    with pytest.raises(FileNotFoundError, match="no-such.toml"):
        drillsim.Case.from_toml(tmp_path / "no-such.toml")
    with pytest.raises(FileNotFoundError):
        drillsim.Case.from_toml(str(tmp_path / "no-such.toml"))


def test_with_edits_by_dotted_path_and_validates_with_the_case_rules():
    case = drillsim.Case.builtin()
    fast = case.with_(**{"operation.desired_speed_rad_s": 30.0, "sections[1].elements": 12})
    # The same as editing the text by hand.
    by_hand = CASE_TEXT.replace("desired_speed_rad_s = 15.0", "desired_speed_rad_s = 30.0")
    i = by_hand.index('name = "drill collar"')
    by_hand = by_hand[:i] + by_hand[i:].replace("elements = 10", "elements = 12", 1)
    assert fast == drillsim.Case.from_toml(by_hand)
    assert fast != case
    assert drillsim.Case.from_toml(fast.to_toml()) == fast
    # A broken rule: the same message as the case file, located in the edited text.
    with pytest.raises(drillsim.CaseError) as info:
        case.with_(**{"sections[1].inner_diameter_m": 0.5})
    e = info.value
    assert e.field == "sections[1].inner_diameter_m"
    assert e.value == "0.5"
    assert "outer_diameter_m" in e.rule
    assert e.line == line_of(case.to_toml(), "inner_diameter_m = 0.0762")
    # A misspelt key names the key and the closest one.
    with pytest.raises(drillsim.CaseError) as info:
        case.with_(**{"operation.desired_sped_rad_s": 30.0})
    assert info.value.field == "operation.desired_sped_rad_s"
    assert "did you mean `desired_speed_rad_s`" in info.value.rule
    # Not a key path, or past a list: ValueError naming the key.
    with pytest.raises(ValueError, match=r"sections\[7\]"):
        case.with_(**{"sections[7].elements": 3})


def test_bad_arguments_raise_value_error_naming_the_argument():
    case = drillsim.Case.builtin()
    bad = [
        (lambda: drillsim.run(case, duration=-1.0), "duration = -1"),
        (lambda: drillsim.run(case, dt="fast"), "dt"),
        (lambda: drillsim.run(case, dt=0.0), "dt = 0"),
        (lambda: drillsim.run(case, integrator="euler"), "integrator"),
        (lambda: drillsim.run(case, duration=10.0, windows=[(5.0, 20.0)]), "windows"),
        (lambda: drillsim.run(case, dt=1e-2), "stability limit"),
        (lambda: drillsim.run(case, progress="yes"), "progress"),
        (lambda: drillsim.run("case.toml"), "drillsim.Case"),
        (lambda: drillsim.mc(samples=1), "samples = 1"),
        (lambda: drillsim.mc(threads=0), "threads = 0"),
        (lambda: drillsim.mc(integrator="dopri45"), "dopri45"),
        (lambda: drillsim.modes(case, count=0), "count = 0"),
        (lambda: drillsim.modes(case, bit="floating"), "bit"),
        (lambda: drillsim.campbell(case, (30.0, 0.0, 5)), "speeds"),
        (lambda: drillsim.map(case, [], [0.6]), "speeds"),
        (lambda: drillsim.Case.builtin("no-such-case"), "no-such-case"),
    ]
    for call, words in bad:
        with pytest.raises(ValueError) as info:
            call()
        assert not isinstance(info.value, drillsim.CaseError), words
        assert words in str(info.value), (words, str(info.value))


def test_step_past_the_stability_limit_in_the_case_is_a_case_error():
    case = drillsim.Case.builtin().with_(**{"simulation.dt_s": 1e-2})
    with pytest.raises(drillsim.CaseError) as info:
        drillsim.run(case)
    assert info.value.field == "simulation.dt_s"
    assert info.value.line == line_of(case.to_toml(), "dt_s =")
    assert "stability limit" in info.value.rule


# ------------------------------------------------------------------------------------------
# Arrays


def short_run():
    case = drillsim.Case.builtin()  # dropped on return: only the result is kept
    return drillsim.run(case, duration=2.0)


def test_arrays_have_the_shapes_and_dtypes_and_outlive_the_case():
    r = short_run()
    gc.collect()
    _ = [np.ones(100_000) for _ in range(20)]  # reuse freed memory, if any was freed
    rows = round(2.0 / 0.01) + 1  # output every 0.01 s over 2 s, both ends
    assert r.time.shape == (rows,)
    assert r.time.dtype == np.float64
    np.testing.assert_allclose(r.time, np.arange(rows) * 0.01, rtol=0, atol=1e-12)
    assert len(r.columns) == 11 + 30  # the fixed channels and one stress per element
    for name in r.columns:
        a = r[name]
        assert a.shape == (rows,) and a.dtype == np.float64 and a.flags.c_contiguous
        # Moved from Rust, not copied: numpy does not own the buffer, Rust's Vec does.
        assert not a.flags.owndata and type(a.base).__name__ == "PySliceContainer"
    # The static state: the bit starts at ω_d = 15 rad/s (docs/model.md §11).
    assert r.bit_speed_rad_s[0] == 15.0
    again = short_run()
    for name in r.columns:
        np.testing.assert_array_equal(r[name], again[name])


def test_to_pandas():
    pd = pytest.importorskip("pandas")
    r = short_run()
    df = r.to_pandas()
    assert isinstance(df, pd.DataFrame)
    assert df.index.name == "time_s" and len(df) == len(r.time)
    np.testing.assert_array_equal(df["wob_n"].to_numpy(), r.wob_n)


def test_progress_callback_reaches_the_total():
    seen = []
    drillsim.run(drillsim.Case.builtin(), duration=20.0, progress=lambda d, t: seen.append((d, t)))
    assert seen and seen[-1] == (20.0, 20.0)
    assert all(b[0] >= a[0] for a, b in zip(seen, seen[1:]))


# ------------------------------------------------------------------------------------------
# Ctrl-C


def interrupted_after(call, delay):
    """Calls `call` on this (the main) thread, Ctrl-C (interrupt_main) after `delay` s; returns
    the seconds from the interrupt to the KeyboardInterrupt."""
    sent = []

    def interrupt():
        sent.append(time.monotonic())
        _thread.interrupt_main()

    timer = threading.Timer(delay, interrupt)
    timer.start()
    try:
        with pytest.raises(KeyboardInterrupt):
            call()
        return time.monotonic() - sent[0]
    finally:
        timer.cancel()


def test_ctrl_c_stops_a_long_mc_within_a_second():
    # 10 000 samples of 80 s: hours of work.
    took = interrupted_after(lambda: drillsim.mc(samples=10_000, seed=1, threads=2), 1.0)
    assert took < 1.0, took
    # The engine's workers have stopped: a new call runs at full speed and gives the result.
    r = drillsim.mc(samples=2, seed=1, duration=1.0, threads=2)
    assert r.summary["samples_completed"] == 2


def test_ctrl_c_stops_a_long_run_and_map_within_a_second():
    case = drillsim.Case.builtin()
    took = interrupted_after(lambda: drillsim.run(case, duration=5000.0), 0.5)
    assert took < 1.0, took
    took = interrupted_after(
        lambda: drillsim.map(case, [10.0, 20.0, 30.0], [0.5, 0.6], duration=2000.0), 0.5
    )
    assert took < 1.0, took


# ------------------------------------------------------------------------------------------
# Monte Carlo, maps and the analyses: the command line's numbers


def test_mc_equals_the_cli_for_the_same_seed(tmp_path):
    out = tmp_path / "mc"
    cli("mc", "--samples", 20, "--seed", 7, "--duration", 4, "--threads", 2, "--out", out)
    expected = json.loads((out / "summary.json").read_text())
    # One thread here, two there: the statistics do not depend on the count.
    r = drillsim.mc(samples=20, seed=7, duration=4.0, threads=1)
    stats = read_csv_columns(out / "stats.csv")
    np.testing.assert_array_equal(r.time, stats.pop("time_s"))
    assert list(stats) == list(r.stats)
    for name, col in stats.items():
        np.testing.assert_array_equal(r.stats[name], col, err_msg=name)
    assert r.summary["windows"] == expected["windows"]
    for key in ("samples", "samples_completed", "s0", "seed", "dt", "steps_per_sample"):
        assert r.summary[key] == expected[key], key
    assert r.mean["bit_speed_rad_s"] is r.stats["bit_speed_rad_s_mean"]
    # Kept paths: the first samples, (rows × 7) each; their mean is not the ensemble's.
    k = drillsim.mc(samples=20, seed=7, duration=4.0, keep_paths=2)
    assert len(k.paths) == 2 and k.paths[0].shape == (len(k.time), 7)
    np.testing.assert_array_equal(k.stats["wob_n_std"], r.stats["wob_n_std"])


def test_map_equals_the_cli(tmp_path):
    out = tmp_path / "map"
    cli("map", "--speeds", "10:30:2", "--hook-load-ratios", "0.5:0.7:2", "--duration", 8,
        "--threads", 2, "--out", out)
    expected = json.loads((out / "summary.json").read_text())
    m = drillsim.map(drillsim.Case.builtin(), [10.0, 30.0], [0.5, 0.7], duration=8.0, threads=1)
    assert m["points"] == expected["points"]
    assert m["ssi"].shape == (2, 2)
    assert m["ssi"][1, 0] == expected["points"][1]["metrics"]["ssi"]  # r_h = 0.7, ω_d = 10


@pytest.mark.parametrize(
    "python_call, cli_args",
    [
        (lambda c: drillsim.static(c), ["static", "--json"]),
        (lambda c: drillsim.modes(c, count=6, bit="off-bottom"),
         ["modes", "--json", "--count", "6", "--bit", "off-bottom"]),
        (lambda c: drillsim.modes(c, count=4, top="fixed"),
         ["modes", "--json", "--count", "4", "--top", "fixed"]),
        (lambda c: drillsim.buckling(c, count=2), ["buckling", "--json", "--count", "2"]),
        (lambda c: drillsim.campbell(c, (0.0, 30.0, 31), orders=[1, 3]),
         ["campbell", "--json", "--speeds", "0:30:31", "--orders", "1,3"]),
    ],
)
def test_analyses_equal_the_cli_json(python_call, cli_args):
    expected = json.loads(cli(*cli_args).stdout)
    assert python_call(drillsim.Case.builtin()) == expected


def test_help_documents_units():
    doc = drillsim.run.__doc__
    for words in ("duration", "[s]", "integrator", "windows", "KeyboardInterrupt", "CaseError"):
        assert words in doc
    assert "[(N·m)²·s]" in drillsim.mc.__doc__


# ------------------------------------------------------------------------------------------
# covariance, uq, tune, mc --control-variate and gain maps: the command line's numbers

# Fields of a summary that are timings or the machine's thread count, not results.
TIMINGS = {"wall_time_s", "deterministic_time_s", "covariance_time_s", "threads"}


def without_timings(d):
    return {k: v for k, v in d.items() if k not in TIMINGS}


@pytest.mark.parametrize("stationary", [False, True])
def test_covariance_equals_the_cli(tmp_path, stationary):
    out = tmp_path / "cov"
    flags = ["--stationary"] if stationary else []
    cli("covariance", "--duration", 0.4, "--s0", 150, "--window", "0.2:0.4", *flags, "--out", out)
    expected = json.loads((out / "summary.json").read_text())
    r = drillsim.covariance(s0=150.0, window=(0.2, 0.4), duration=0.4, stationary=stationary)
    stats = read_csv_columns(out / "stats.csv")
    np.testing.assert_array_equal(r.time, stats.pop("time_s"))
    assert list(stats) == list(r.stats)
    for name, col in stats.items():
        np.testing.assert_array_equal(r.stats[name], col, err_msg=name)
    assert without_timings(r.summary) == without_timings(expected)
    assert r.summary["method"] == "linear-covariance" and r.summary["stationary"] is stationary
    # σ > 0 under noise (the recursion ran), and the standard errors are 0 (no sampling).
    assert r.std["tob_nm"][-1] > 0 and not r.stats["tob_nm_se_std"].any()


def test_mc_control_variate_equals_the_cli(tmp_path):
    out = tmp_path / "mc"
    cli("mc", "--samples", 4, "--seed", 2, "--duration", 0.4, "--window", "0.2:0.4",
        "--control-variate", "--threads", 2, "--out", out)
    expected = json.loads((out / "summary.json").read_text())
    r = drillsim.mc(samples=4, seed=2, duration=0.4, window=(0.2, 0.4), threads=1,
                    control_variate=True)
    cv = dict(r.summary["control_variate"])
    want = dict(expected["control_variate"])
    cv.pop("wall_time_s"), want.pop("wall_time_s")
    assert cv == want and cv["samples"] == 4
    # The plain statistics are those of stats.csv, as without the control variate.
    stats = read_csv_columns(out / "stats.csv")
    for name in r.stats:
        np.testing.assert_array_equal(r.stats[name], stats[name], err_msg=name)
    # Without it, no control variate is run.
    assert drillsim.mc(samples=2, seed=2, duration=0.4).summary.get("control_variate") is None


@pytest.mark.parametrize("sobol", [False, True])
def test_uq_equals_the_cli(tmp_path, sobol):
    out = tmp_path / "uq"
    flags = ["--sobol"] if sobol else []
    n = 2 if sobol else 4
    cli("uq", "--samples", n, "--seed", 3, "--duration", 4, "--threads", 2, *flags, "--out", out)
    r = drillsim.uq(samples=n, seed=3, duration=4.0, threads=1, sobol=sobol)
    assert r.samples_csv == (out / "samples.csv").read_text()
    assert r.summary == json.loads((out / "summary.json").read_text())
    # The per-run table: one entry per run (N, or N (d + 2) for the Saltelli design).
    runs = n * (2 + 2) if sobol else n
    assert len(r.table["design"]) == runs and r.table["run"].dtype == np.int64
    with open(out / "samples.csv", newline="") as f:
        rows = list(csv.DictReader(f))
    for path in ("bit.mu0", "rock.youngs_modulus_pa"):
        np.testing.assert_array_equal(r.inputs[path], [float(x[path]) for x in rows])
    np.testing.assert_array_equal(r.table["ssi"], [float(x["ssi"]) for x in rows])
    assert (r.summary["sobol"] is not None) is sobol


def test_tune_equals_the_cli(tmp_path):
    tuned_file = tmp_path / "tuned.toml"
    expected = json.loads(
        cli("tune", "--json", "--factor", 2, "--inertia", 500, "--out", tuned_file).stdout
    )
    case = drillsim.Case.builtin()
    report, tuned = drillsim.tune(case, factor=2.0, inertia=500.0, tuned_case=True)
    assert report == expected
    assert report["kp"] == 2.0 * report["impedance"]  # k_p = F ζ
    assert report["ki"] == report["omega_s"] ** 2 * 500.0  # k_i = ω_s² J_td
    assert tuned.to_toml() == tuned_file.read_text()
    assert tuned == drillsim.Case.from_toml(tuned_file)
    assert drillsim.tune(case, factor=2.0, inertia=500.0) == expected


def test_gain_maps_equal_the_cli(tmp_path):
    case = drillsim.Case.builtin()
    out = tmp_path / "kp"
    cli("map", "--kp", "200:600:2", "--ki", "0:1500:2", "--inertia", 500, "--duration", 4,
        "--threads", 2, "--out", out)
    expected = json.loads((out / "summary.json").read_text())
    g = expected["gains"]
    m = drillsim.map(case, kp=g["kp_nm_s_rad"], ki=g["ki_nm_rad"], inertia=500.0, duration=4.0,
                     threads=1)
    assert m["points"] == expected["points"] and m["gains"] == g
    assert m["ssi"].shape == (2, 2)
    assert m["ssi"][1, 0] == expected["points"][1]["metrics"]["ssi"]  # k_p = 200, k_i = 1500
    out = tmp_path / "factor"
    cli("map", "--factor", "0.5:1.5:2", "--inertia", 500, "--duration", 4, "--threads", 2,
        "--out", out)
    expected = json.loads((out / "summary.json").read_text())
    m = drillsim.map(case, factor=[0.5, 1.5], inertia=500.0, duration=4.0, threads=1)
    assert m["points"] == expected["points"] and m["gains"] == expected["gains"]
    assert m["ssi"].shape == (1, 2)


@pytest.mark.parametrize(
    "call, words",
    [
        (lambda c: drillsim.covariance(s0=-1.0), "s0 = -1"),
        (lambda c: drillsim.covariance(duration=-2.0), "duration = -2"),
        (lambda c: drillsim.covariance(c.with_(**{"simulation.integrator": "central"})),
         "simulation.integrator"),
        (lambda c: drillsim.uq(samples=1), "samples = 1"),
        (lambda c: drillsim.uq(c), "no [[uncertain]] entries"),
        (lambda c: drillsim.uq(threads=0), "threads = 0"),
        (lambda c: drillsim.tune(c, factor=0.0, inertia=500.0), "factor = 0"),
        (lambda c: drillsim.tune(c), "inertia"),
        (lambda c: drillsim.tune(c, inertia=-5.0), "inertia = -5"),
        (lambda c: drillsim.mc(samples=2, integrator="central", control_variate=True),
         "control_variate"),
        (lambda c: drillsim.map(c, kp=[100.0], inertia=500.0), "kp and ki go together"),
        (lambda c: drillsim.map(c, kp=[-1.0], ki=[0.0], inertia=500.0), "kp"),
        (lambda c: drillsim.map(c, kp=[1.0], ki=[0.0], factor=[1.0], inertia=500.0), "factor"),
        (lambda c: drillsim.map(c, factor=[1.0]), "inertia"),
        (lambda c: drillsim.map(c, [10.0], [0.5], kp=[1.0], ki=[1.0], inertia=500.0), "speeds"),
        (lambda c: drillsim.map(c, [10.0], [0.5], inertia=500.0), "inertia = 500"),
        (lambda c: drillsim.map(c), "speeds and hook_load_ratios"),
    ],
)
def test_new_functions_refuse_bad_arguments_with_value_error(call, words):
    with pytest.raises(ValueError) as e:
        call(drillsim.Case.builtin())
    assert words in str(e.value)
    assert not isinstance(e.value, drillsim.CaseError)


def test_ctrl_c_stops_a_long_uq_and_covariance_within_a_second():
    # 10 000 runs of 80 s, and the covariance of 2000 s: hours of work.
    took = interrupted_after(lambda: drillsim.uq(samples=10_000, threads=2), 1.0)
    assert took < 1.0, took
    took = interrupted_after(lambda: drillsim.covariance(duration=2000.0), 0.5)
    assert took < 1.0, took
