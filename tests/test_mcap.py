"""Telemetry as MCAP beside the CSV: every tick on every channel, read back with the mcap
library's own reader (not ours), the same values as the CSV, the supervisor's state changes
as foxglove.Log entries, and the format chosen in the run config."""

import json

import numpy as np
import pytest

from config import CONFIG_DIR, ConfigError
from runtime.core.paths import load_path
from runtime.core.supervisor import State
from runtime.core.telemetry import read_telemetry
from runtime.service.run_config import load_run_config

mcap_reader = pytest.importorskip("mcap.reader")

PATH = """name: short
points:
  - {slew: 0.05, main: 1.34}
"""


def run_config(tmp_path, fmt="mcap"):
    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        f"controller: {CONFIG_DIR}/controllers/path_p_ff.yaml\nclock: simulated\n"
        f"hal: {{backend: sim}}\ntelemetry: {{format: {fmt}}}\n"
    )
    return load_run_config(cfg)


def simulate(tmp_path, estop_at=None):
    """A short path on the in-process plant, lockstep, recorded as CSV and MCAP."""
    from runtime.service.mcap_writer import attach
    from runtime.service.runtime_service import RuntimeService

    rc = run_config(tmp_path)
    assert rc.telemetry_format == "mcap"
    out = tmp_path / "run"
    out.mkdir()
    svc = RuntimeService(rc, out, lockstep_telemetry=True)  # the format attaches the sink
    assert len(svc.telemetry.sinks) == 1
    assert attach(svc, out) is svc.telemetry.sinks[0]  # once only, however often asked
    svc.telemetry.start()
    spec = load_path("short.yaml", rc.controller.crane, svc.axes, text=PATH)
    reply = svc.start_path(spec)

    def on_tick(k):
        if k == estop_at:
            svc.loop.submit("estop")

    try:
        why = svc.run(reply, settle_s=0.5, max_s=60, on_tick=on_tick)
    finally:
        svc.close()
    return out, why, svc


def messages(path):
    with path.open("rb") as f:
        reader = mcap_reader.make_reader(f)
        summary = reader.get_summary()
        out = {}
        for schema, channel, message in reader.iter_messages():
            out.setdefault(channel.topic, []).append(
                (schema, message.log_time, json.loads(message.data))
            )
    return summary, out


def test_every_tick_is_in_the_mcap_with_the_csv_values(tmp_path):
    out, why, svc = simulate(tmp_path)
    assert why == "done" and svc.telemetry.dropped == 0
    csv = read_telemetry(out / "telemetry.csv")
    n = len(csv["tick"])
    assert n > 100
    summary, msgs = messages(out / "telemetry.mcap")
    counts = {
        summary.channels[c].topic: k for c, k in summary.statistics.channel_message_counts.items()
    }
    for topic in ("/crane/joint_states", "/crane/joint_references", "/crane/valves"):
        assert counts[topic] == n, topic
    assert counts["/crane/swing"] == n and counts["/crane/loop"] == n
    loop = [m for _, _, m in msgs["/crane/loop"]]
    assert [m["tick"] for m in loop] == list(range(n))  # every tick, in order, none twice
    times = np.array([t for _, t, _ in msgs["/crane/loop"]])
    assert np.allclose(np.diff(times), 10_000_000)  # 10 ms apart: logical time
    js = [m for _, _, m in msgs["/crane/joint_states"]]
    assert js[0]["name"] == ["slew", "main", "knuckle"]
    for i, a in enumerate(js[0]["name"]):
        assert np.allclose([m["position"][i] for m in js], csv[f"x_{a}"], rtol=1e-9, atol=1e-12)
        ref = [m["position"][i] for _, _, m in msgs["/crane/joint_references"]]
        assert np.allclose(ref, csv[f"path.x_ref_{a}"], rtol=1e-9, atol=1e-12)
    u = [m["main"] for _, _, m in msgs["/crane/valves"]]
    assert np.allclose(u, csv["u_main"], rtol=1e-9, atol=1e-12) and max(map(abs, u)) > 0.05
    swing = msgs["/crane/swing"][0][2]
    assert {"alpha", "beta", "alpha_true", "beta_true"} <= swing.keys()
    log = [m["message"] for _, _, m in msgs["/crane/supervisor"]]
    assert log[0] == "tick 0: RUNNING" and log[-1].endswith("RUNNING -> IDLE"), log
    # every message carries only fields its channel's JSON schema declares (what the tools
    # build their trees from), and the schema is JSON Schema
    for topic, ms in msgs.items():
        schema = ms[0][0]
        assert schema.encoding == "jsonschema"
        props = json.loads(schema.data)["properties"]
        assert all(m.keys() <= props.keys() for _, _, m in ms), topic
    assert msgs["/crane/supervisor"][0][0].name == "foxglove.Log"


def test_an_estop_is_logged_and_the_valves_read_neutral_after_it(tmp_path):
    out, why, _ = simulate(tmp_path, estop_at=150)
    assert why == "estop"
    _, msgs = messages(out / "telemetry.mcap")
    log = [(m["level"], m["message"]) for _, _, m in msgs["/crane/supervisor"]]
    assert log[-1][0] == 3 and "RUNNING -> ESTOP" in log[-1][1]
    loop = [m for _, _, m in msgs["/crane/loop"]]
    first = next(i for i, m in enumerate(loop) if m["state"] == State.ESTOP.value)
    valves = [m for _, _, m in msgs["/crane/valves"]][first:]
    assert valves and all(v[k] == 0.0 for v in valves for k in ("slew", "main", "knuckle"))


def test_csv_is_the_default_and_a_bad_format_names_the_key(tmp_path):
    cfg = tmp_path / "plain.yaml"
    cfg.write_text(f"controller: {CONFIG_DIR}/controllers/path_p_ff.yaml\nhal: {{backend: sim}}\n")
    assert load_run_config(cfg).telemetry_format == "csv"
    with pytest.raises(ConfigError, match=r"telemetry\.format.*csv, mcap"):
        run_config(tmp_path, fmt="parquet")


def test_mcap_without_its_extra_is_refused_at_load_naming_the_extra(tmp_path, monkeypatch):
    import importlib.util

    real = importlib.util.find_spec
    monkeypatch.setattr(
        importlib.util, "find_spec", lambda n, *a: None if n == "mcap" else real(n, *a)
    )
    with pytest.raises(ConfigError, match=r"pip install 'crane-runtime\[mcap\]'"):
        run_config(tmp_path)


def test_a_failing_sink_is_a_telemetry_fault_and_the_csv_goes_on(tmp_path):
    from runtime.core.telemetry import Telemetry

    class Broken:
        closed = False

        def write(self, block):
            raise OSError("disk full")

        def close(self):
            self.closed = True

    sink = Broken()
    t = Telemetry(["tick", "t"], tmp_path / "telemetry.csv")
    t.add_sink(sink)
    t.start()
    for k in range(20):
        row = t.row()
        row[0], row[1] = k, k * 0.01
        t.commit()
    t.close()
    assert "Broken: OSError: disk full" in t.problem() and sink.closed
    assert len(read_telemetry(tmp_path / "telemetry.csv")["tick"]) == 20


def test_crane_run_records_mcap_when_its_run_config_asks(tmp_path):
    """The format is the run config's: `crane run --out DIR` writes both files, and every
    tick of the CSV is in the MCAP."""
    import subprocess
    import sys

    cfg = tmp_path / "run.yaml"
    cfg.write_text(
        f"controller: {CONFIG_DIR}/controllers/path_p_ff.yaml\nclock: simulated\n"
        f"hal: {{backend: sim}}\ntelemetry: {{format: mcap}}\n"
    )
    path = tmp_path / "short.yaml"
    path.write_text(PATH)
    out = tmp_path / "run"
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "runtime.cli",
            "run",
            "--config",
            str(cfg),
            "--no-commands",
            "--path",
            str(path),
            "--out",
            str(out),
            "--max-seconds",
            "30",
        ],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert r.returncode == 0, r.stderr
    rows = read_telemetry(out / "telemetry.csv")
    _, topics = messages(out / "telemetry.mcap")
    assert len(topics["/crane/joint_states"]) == len(rows["tick"]) > 50
