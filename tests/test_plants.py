"""Plants by name or file: `crane sim --plant`, `crane emulator --plant`, `crane hil --plant`,
the sim HAL's `hal.sim.plant` in run configs, and crane sim's truth.csv.

The runs are `crane sim`'s own entry point in this process (the command line is tested in
test_sim_cli.py) on a short path, so the compiled kernel is loaded once.
"""

import json

import numpy as np
import pytest
import yaml

from config import CONFIG_DIR, ConfigError
from io_drivers.factory import make_hal
from plant_emulator import node
from plant_emulator.params import plant_names
from runtime.apps import hil, sim_command
from runtime.apps.sim import TRUTH_CSV
from runtime.core.telemetry import read_telemetry
from runtime.service.run_config import load_run_config

SHORT_PATH = """\
start: {slew: 0.0, main: 1.30, knuckle: 1.90, telescope: 2.0}
points:
  - {main: 1.33}
"""
KNOWN = ", ".join(plant_names())
NOMINAL = CONFIG_DIR / "emulator" / "nominal.yaml"
FLEX_K = float(yaml.safe_load(NOMINAL.read_text())["flexibility"]["stiffness"])  # N m/rad


@pytest.fixture(scope="module")
def short_path(tmp_path_factory):
    p = tmp_path_factory.mktemp("path") / "short.yaml"
    p.write_text(SHORT_PATH)
    return p


@pytest.fixture(scope="module")
def my_plant(tmp_path_factory):
    """A plant file of our own, standing on the nominal plant with half its flex stiffness."""
    p = tmp_path_factory.mktemp("plant") / "soft.yaml"
    p.write_text(f"base: nominal.yaml\nflexibility: {{stiffness: {FLEX_K / 2}}}\n")
    return p


LOAD = ("--payload-mass", "150", "--no-progress")


def sim(capsys, *args: str) -> tuple[int, str, str]:
    code = sim_command.main([*args, "--no-progress"])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.fixture(scope="module")
def runs(tmp_path_factory, short_path, my_plant):
    """One short crane sim per plant: nominal, lab, and a plant file; (exit code, out dir)."""
    res = {}
    for name, plant in (("nominal", "nominal"), ("lab", "lab"), ("file", str(my_plant))):
        out = tmp_path_factory.mktemp(name)
        code = sim_command.main(
            [str(short_path), "--out", str(out), "--plant", plant, "--settle", "0.5", *LOAD]
        )
        res[name] = code, out
    return res


@pytest.mark.parametrize("which", ["nominal", "lab", "file"])
def test_crane_sim_runs_on_each_plant_and_names_it_in_the_summary(runs, which, my_plant):
    code, out = runs[which]
    assert code == 0
    s = json.loads((out / "summary.json").read_text())
    name, file = {
        "nominal": ("nominal", NOMINAL),
        "lab": ("lab", CONFIG_DIR / "emulator" / "lab.yaml"),
        "file": ("soft", my_plant),
    }[which]
    assert s["plant"] == {"name": name, "file": str(file.resolve())}
    assert s["fault"] is None and s["actuators"]["main"]["max_abs_error"] < 0.01


def deflection(out) -> np.ndarray:
    """tip - tip_rigid of every tick of a run's truth.csv, (ticks, 3), m."""
    truth = read_telemetry(out / "truth.csv")
    return np.stack([truth[f"tip_{a}"] - truth[f"tip_rigid_{a}"] for a in "xyz"], axis=1)


def test_the_plant_given_is_the_plant_simulated(runs):
    """The plant file's flex spring is half as stiff as the nominal's: with the same load on
    the same path the boom deflects about twice as far, so --plant FILE reached the emulator
    (not only the summary)."""
    nominal = np.linalg.norm(deflection(runs["nominal"][1]), axis=1)
    soft = np.linalg.norm(deflection(runs["file"][1]), axis=1)
    assert len(soft) == len(nominal)
    assert 1.7 < np.median(soft / nominal) < 2.3


def test_truth_csv_has_every_tick_of_the_plants_ground_truth(runs):
    out = runs["nominal"][1]
    header = (out / "truth.csv").read_text().splitlines()[0]
    assert header == ",".join(TRUTH_CSV)
    truth = read_telemetry(out / "truth.csv")
    tel = read_telemetry(out / "telemetry.csv")
    n = len(tel["tick"])
    assert n > 100 and all(len(truth[c]) == n for c in TRUTH_CSV)  # one row per tick
    assert all(np.isfinite(truth[c]).all() for c in TRUTH_CSV)
    # the plant's own clock, one tick apart; row k is telemetry row k (same truth columns)
    assert np.allclose(np.diff(truth["t"]), 0.01)
    for c in ("tip_x", "tip_y", "tip_z"):
        assert np.allclose(truth[c], tel[c], rtol=0, atol=1e-8), c
    assert np.allclose(truth["alpha"], tel["alpha_true"], rtol=0, atol=1e-8)
    assert np.allclose(truth["energy_j"], tel["energy_j"], rtol=1e-9)
    assert truth["energy_j"][-1] > truth["energy_j"][0]  # the path drew oil


def test_truth_csv_tip_and_rigid_tip_differ_by_the_flex_deflection(runs):
    """With a load on the hook the flex spring deflects: the tip hangs below where the rigid
    boom would put it, by millimetres to centimetres, in every tick."""
    d = deflection(runs["nominal"][1])
    size = np.linalg.norm(d, axis=1)
    assert (size > 1e-3).all() and (size < 0.2).all()
    assert (d[:, 2] < 0).all()  # it sags


def test_an_unknown_plant_is_refused_naming_the_known_ones(capsys, short_path, tmp_path):
    code, _, err = sim(capsys, str(short_path), "--out", str(tmp_path / "o"), "--plant", "labb")
    assert code == 1
    assert err.startswith("crane sim: --plant: 'labb': no such plant") and KNOWN in err, err
    assert not (tmp_path / "o").exists()  # refused before anything was built or written
    code, _, err = sim(capsys, str(short_path), "--out", str(tmp_path / "o"), "--plant", "x.yaml")
    assert code == 1 and "'x.yaml': no such plant" in err
    assert node.main(["--plant", "labb"]) == 1
    assert KNOWN in capsys.readouterr().err
    assert hil.main(["--config", "config/run/hil_udp.yaml", "--plant", "labb"]) == 1
    assert capsys.readouterr().err.startswith("crane hil: --plant: 'labb': no such plant")


def test_a_malformed_plant_file_is_refused_with_its_file_and_key(capsys, short_path, tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: nominal.yaml\noil: {bulk_modulus: -1}\n")
    code, _, err = sim(capsys, str(short_path), "--out", str(tmp_path / "o"), "--plant", str(bad))
    assert code == 1 and "bad.yaml (on base" in err and "oil.bulk_modulus" in err, err


@pytest.mark.parametrize("value", ["61", "-1", "nan", "inf", "1e400", "soon"])
def test_settle_beyond_60_s_or_not_a_finite_number_is_refused(capsys, short_path, value):
    with pytest.raises(SystemExit) as exc:
        sim_command.main([str(short_path), "--out", "o", "--settle", value])
    assert exc.value.code == 2
    assert f"--settle: expected seconds from 0 to 60, got '{value}'" in capsys.readouterr().err


def test_settle_up_to_60_s_is_accepted():
    assert sim_command.settle_seconds("60") == 60.0
    assert sim_command.settle_seconds("0") == 0.0


def run_config(tmp_path, sim: dict):
    data = {
        "controller": str(CONFIG_DIR / "controllers" / "path_p_ff.yaml"),
        "clock": "simulated",
        "hal": {"backend": "sim", "sim": sim},
    }
    p = tmp_path / "cfg" / "run.yaml"
    p.parent.mkdir(exist_ok=True)
    p.write_text(yaml.safe_dump(data))
    return p


def test_a_run_config_names_its_plant_by_name_or_by_a_file_next_to_it(tmp_path):
    rc = load_run_config(run_config(tmp_path, {"plant": "lab"}))
    assert make_hal(rc.hal).plant["name"] == "lab"
    (tmp_path / "cfg" / "mine.yaml").write_text("base: nominal.yaml\npayload: {mass: 99.0}\n")
    p = run_config(tmp_path, {"plant": "mine.yaml"})  # relative to the config, not the cwd
    hal = make_hal(load_run_config(p).hal)
    assert hal.plant == {"name": "mine", "file": str((tmp_path / "cfg" / "mine.yaml").resolve())}
    assert hal.emu.params.payload_mass == 99.0
    rc = load_run_config(run_config(tmp_path, {}))
    assert make_hal(rc.hal).plant["name"] == "nominal"  # the default


def test_the_shipped_sim_run_config_names_the_nominal_plant():
    rc = load_run_config(CONFIG_DIR / "run" / "sim.yaml")
    assert rc.hal.section("sim").string("plant") == "nominal"


@pytest.mark.parametrize(
    "sim, key, message",
    [
        ({"plant": "labb"}, "hal.sim.plant", f"no such plant 'labb': not one of {KNOWN}"),
        ({"plant": "gone.yaml"}, "hal.sim.plant", "and no file"),
        ({"plant": 7}, "hal.sim.plant", "expected a string, got 7"),
        ({"emulator": "lab"}, "hal.sim.emulator", "renamed: name the plant with plant:"),
    ],
)
def test_a_run_config_with_a_bad_plant_is_refused_at_load(tmp_path, sim, key, message):
    p = run_config(tmp_path, sim)
    with pytest.raises(ConfigError) as exc:
        load_run_config(p)
    text = str(exc.value)
    assert text.startswith(f"{p}: {key}: ") and message in text, text


def test_a_run_config_whose_plant_file_is_malformed_names_both(tmp_path):
    (tmp_path / "cfg").mkdir()
    (tmp_path / "cfg" / "bad.yaml").write_text("base: nominal.yaml\noil: {bulk_modulus: -1}\n")
    p = run_config(tmp_path, {"plant": "bad.yaml"})
    with pytest.raises(ConfigError) as exc:
        make_hal(load_run_config(p).hal)
    text = str(exc.value)
    assert text.startswith(f"{p}: hal.sim.plant: the plant file is invalid: ") and (
        "bad.yaml (on base" in text and "oil.bulk_modulus" in text
    ), text


def test_a_sim_pose_outside_the_plants_strokes_is_keyed_to_the_pose(tmp_path):
    p = run_config(tmp_path, {"plant": "lab", "pose": {"main": 2.5}})
    with pytest.raises(ConfigError, match=r"hal\.sim\.pose: main = 2.5 is outside \[1.06, 1.81\]"):
        make_hal(load_run_config(p).hal)
    p = run_config(tmp_path, {"payload_mass": 5000.0})
    with pytest.raises(ConfigError, match=r"run.yaml: hal.sim: payload mass 5000 kg"):
        make_hal(load_run_config(p).hal)
