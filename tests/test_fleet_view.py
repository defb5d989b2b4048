"""tools/fleet.py's pure table (decoded payloads in, text rows out) and the recording file format of
tools/zenoh_record.py / zenoh_replay.py, without a network."""

from __future__ import annotations

import io
import math
import sys

import pytest

from protocols import zenoh_schema as zs
from tests.conftest import ROOT

sys.path.insert(0, str(ROOT / "tools"))

from fleet import FleetModel, build_table, tracking_error
from zenoh_record import RecordingError, RecordingWriter, read_recording
from zenoh_replay import plot, series, summary

NAN = math.nan
COUNTERS = (0,) * len(zs.COUNTER_NAMES)


def status(armed=True, mode=zs.Mode.OFFBOARD, failsafe=0, link=zs.LinkFlags.VEHICLE,
           source=zs.SetpointSource.ZENOH, failed=0, age=0.012) -> zs.Status:
    return zs.Status(1, 1000, armed, mode, failsafe, link, source, zs.Controller.TRANSFORMED, 8, failed, age, 0.05,
                     COUNTERS)


def state(nu=(0.1, 0.0, 0.0, 0.0, 0.0, 0.0), mask=63) -> zs.State:
    return zs.State(1, 1000, mask, nu, (0.0,) * 6, (1.0, 0.0, 0.0, 0.0))


def setpoint(nu_d=(0.4, 0.0, 0.0, 0.0, 0.0, 0.0), mask=63, source_id="planner") -> zs.Setpoint:
    return zs.Setpoint(1, 1000, mask, zs.SetpointSource.ZENOH, source_id, 0, nu_d)


def test_tracking_error_over_common_finite_dofs():
    assert tracking_error(state(), setpoint()) == pytest.approx(0.3)
    three = (0.1, 0.0, NAN, NAN, NAN, 0.2)          # a surge-sway-yaw vessel
    assert tracking_error(state(three, 0b100011), setpoint((0.5, 0.3, NAN, NAN, NAN, 0.2), 0b100011)) == \
        pytest.approx(0.5)
    assert tracking_error(None, setpoint()) is None
    assert tracking_error(state(mask=0), setpoint()) is None


def test_table_rows_show_every_column():
    model = FleetModel(stale_after_s=3.0, remove_after_s=10.0)
    model.update("rov2", status(failsafe=zs.Failsafe.THRUSTER_FAILED, failed=0b1001,
                                link=zs.LinkFlags.VEHICLE | zs.LinkFlags.ZENOH_SETPOINTS), 10.0)
    model.update("rov2", state(), 10.0)
    model.update("rov2", setpoint(), 10.0)
    model.update("boat1", status(armed=False, mode=zs.Mode.POSITION, source=zs.SetpointSource.NONE,
                                 failsafe=zs.Failsafe.TELEMETRY_LOST, link=0, age=NAN), 10.5)
    lines = model.table(11.0)
    assert lines[0].split() == ["VEHICLE", "ARMED", "MODE", "SOURCE", "|nu_d-nu|", "LINK", "FAILSAFE", "FAILED",
                                "AGE"]
    boat, rov = lines[1], lines[2]                   # sorted by name
    assert boat.split()[:4] == ["boat1", "disarmed", "position", "none"]
    assert "VEH-DOWN" in boat and "TLM-LOST" in boat and "0.5s" in boat
    assert rov.split()[:5] == ["rov2", "ARMED", "offboard", "zenoh:planner", "0.300"]
    assert "veh zen 12ms" in rov and "thr-fail" in rov and " 0,3 " in rov and "1.0s" in rov
    assert lines[0].index("MODE") == boat.index("position") == rov.index("offboard")     # aligned columns


def test_stale_then_removed():
    model = FleetModel(stale_after_s=2.0, remove_after_s=5.0)
    model.update("rov1", status(), 0.0)
    model.update("rov2", status(), 0.0)
    model.update("rov2", status(), 3.0)
    lines = model.table(3.5)
    assert "STALE" in lines[1] and "rov1" in lines[1]
    assert "STALE" not in lines[2]
    lines = model.table(6.0)                         # rov1 silent 6 s > 5 s: gone
    assert [line.split()[0] for line in lines[1:]] == ["rov2"]
    assert model.table(100.0)[-1] == "(no vehicles yet)"


def test_ingest_decodes_and_counts_garbage():
    model = FleetModel()
    assert model.ingest("gcs_bridge/rov1/status", zs.encode(status()), 0.0)
    assert model.ingest("gcs_bridge/rov1/state", zs.encode(state()), 0.0)
    assert not model.ingest("gcs_bridge/rov1/state", zs.encode(status()), 0.0)      # wrong kind for the key
    assert not model.ingest("gcs_bridge/rov1/status", b"junk", 0.0)
    assert not model.ingest("gcs_bridge/rov1/wrench", zs.encode(zs.Wrench(0, 0, 63, *(((0.0,) * 6,) * 3))), 0.0)
    assert not model.ingest("elsewhere/x", b"", 0.0)
    assert model.malformed == 4 and list(model.vehicles) == ["rov1"]
    assert "rov1" in build_table(model.vehicles.values(), 0.0)[1]


def test_vehicle_seen_only_by_state_has_placeholders():
    model = FleetModel()
    model.update("rov9", state(), 0.0)
    row = model.table(0.0)[1].split()
    assert row[:4] == ["rov9", "?", "?", "?"]


# ---------------------------------------------------------------------------------------------- recordings

def _recording(tmp_path, n=20):
    path = tmp_path / "r.zrec"
    with open(path, "w") as f:
        w = RecordingWriter(f, ["gcs_bridge/**"])
        for k in range(n):
            w.write("gcs_bridge/rov1/state", zs.encode(state((0.01 * k, 0, 0, 0, 0, 0))), t_s=0.01 * k)
            w.write("gcs_bridge/rov1/setpoint", zs.encode(setpoint()), t_s=0.01 * k)
        w.write("gcs_bridge/rov1/cmd/velocity", b"not ours", t_s=0.5)
    return path


def test_recording_round_trip_and_summary(tmp_path):
    path = _recording(tmp_path)
    header, records = read_recording(path)
    records = list(records)
    assert header["version"] == 1 and len(records) == 41
    assert records[0].payload == zs.encode(state((0.0, 0, 0, 0, 0, 0)))
    lines = summary(records)
    assert lines[1].split() == ["gcs_bridge/rov1/cmd/velocity", "1", "0.0", "1"]
    assert lines[3].split() == ["gcs_bridge/rov1/state", "20", "100.0", "0"]
    s = series(records)["rov1"]
    assert len(s.nu) == 20 and s.nu[-1][1][0] == pytest.approx(0.19)


def test_truncated_recording_and_bad_files(tmp_path):
    path = _recording(tmp_path, n=3)
    text = path.read_text()
    path.write_text(text[: len(text) - 10])           # cut the last line
    assert len(list(read_recording(path)[1])) == 6
    bad = tmp_path / "bad.zrec"
    bad.write_text("hello\n")
    with pytest.raises(RecordingError, match="is not a zenoh recording"):
        read_recording(bad)
    bad.write_text('{"format": "gcs_bridge.zenoh_recording", "version": 7}\n')
    with pytest.raises(RecordingError, match="version 7 is not supported"):
        read_recording(bad)
    with pytest.raises(RecordingError, match="cannot open"):
        read_recording(tmp_path / "missing.zrec")


def test_plot_writes_a_png(tmp_path):
    out = tmp_path / "plot.png"
    plot(series(read_recording(_recording(tmp_path))[1]), out)
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_writer_is_json_lines():
    buf = io.StringIO()
    w = RecordingWriter(buf, ["k/**"])
    w.write("k/a", b"\x00\x01", t_s=1.5)
    lines = buf.getvalue().splitlines()
    assert lines[1] == '{"t": 1.5, "key": "k/a", "payload": "AAE="}'
