"""The generated dialect (protocols/mavlink/generated/development.py): exactly what pymavlink's mavgen makes of
the XML kept in protocols/mavlink/definitions/, and on the wire the same as pymavlink's common dialect for
every message both define (newer definitions may only append MAVLink 2 extension fields)."""

from __future__ import annotations

from pathlib import Path

import pymavlink.dialects.v20.common as pymavlink_common

from protocols.mavlink.generated import development
from tests.conftest import ROOT
from tools.generate_dialect import OUTPUT, generate


def test_the_committed_dialect_is_the_generators_output(tmp_path: Path):
    fresh = tmp_path / "development.py"
    generate(fresh)
    assert fresh.read_bytes() == OUTPUT.read_bytes(), "regenerate with: .venv/bin/python tools/generate_dialect.py"


def test_every_message_pymavlink_knows_is_the_same_on_the_wire():
    extended = []
    for msg_id, old in pymavlink_common.mavlink_map.items():
        new = development.mavlink_map[msg_id]
        assert (new.msgname, new.crc_extra) == (old.msgname, old.crc_extra), msg_id
        k = len(old.fieldnames)
        assert new.fieldnames[:k] == old.fieldnames and new.fieldtypes[:k] == old.fieldtypes, old.msgname
        assert new.array_lengths[:k] == old.array_lengths, old.msgname
        if len(new.fieldnames) > k:
            extended.append(old.msgname)     # crc_extra unchanged: the appended fields are extensions
    assert len(extended) < 20, extended


def test_the_messages_the_ground_station_work_needs_are_there():
    assert development.MAVLINK_MSG_ID_PROTOCOL_VERSION == 300
    assert development.MAVLINK_MSG_ID_CONTROL_STATUS == 512
    assert development.MAV_CMD_REQUEST_OPERATOR_CONTROL == 32100
    assert development.MAV_RESULT_NOT_IN_CONTROL == 10
    source = (ROOT / "protocols" / "mavlink" / "definitions" / "SOURCE").read_text()
    assert "de1e078a3a7c53c9262a95b7417959a0f8bf4150" in source
