"""The channel registry, the generated proto module and docs/channels.md stay in sync."""

from __future__ import annotations

import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import pytest

from auvlog import channels
from auvlog.proto import auvlog_pb2

ROOT = Path(__file__).resolve().parents[1]
PROTO = ROOT / "auvlog" / "proto"

# The field-name contract other packages code against (from the design brief).
CONTRACT = {
    "PlantState": "t_sim_s wall_time_ns step v_mps r_radps psi_rad x_m y_m rudder_rad "
                  "rudder_cmd_rad u0_mps",
    "LinkStats": "t_sim_s wall_time_ns tx_packets rx_packets tx_bytes rx_bytes bad_crc "
                 "bad_signature unsigned_rejected lost_by_sequence unknown_msgid oversize "
                 "rejected_values resent duplicates latency_last_s latency_p50_s latency_max_s",
    "LoopLatency": "t_sim_s wall_time_ns step latency_s",
    "MavlinkPacket": "t_sim_s wall_time_ns direction data peer accepted",
    "ControllerInput": "t_sim_s wall_time_ns step psi_rad r_radps v_mps x_m y_m",
    "Estimate": "t_sim_s wall_time_ns v_hat_mps r_hat_radps psi_hat_rad psi_err_rad",
    "RudderCommand": "t_sim_s wall_time_ns step nominal_rad switching_rad total_rad "
                     "applied_rad sigma psi_ref_rad psi_ref_rate_radps",
    "Guidance": "t_sim_s wall_time_ns wp_index mode xte_m along_track_m wp_dist_m "
                "psi_cmd_rad psi_track_rad sigma",
    "Mission": "t_sim_s wall_time_ns waypoints source",
    "Waypoint": "x_m y_m watch_radius_m",
    "RejectedDatagram": "t_sim_s wall_time_ns peer size_bytes reason head suppressed",
}


@pytest.mark.parametrize("name", sorted(CONTRACT))
def test_field_names_are_the_contract(name: str) -> None:
    desc = getattr(auvlog_pb2, name).DESCRIPTOR
    assert [f.name for f in desc.fields] == CONTRACT[name].split()
    if "t_sim_s" in desc.fields_by_name:
        assert desc.fields_by_name["t_sim_s"].number == 1
        assert desc.fields_by_name["wall_time_ns"].number == 2


def test_enums() -> None:
    d = auvlog_pb2.MavlinkPacket.Direction
    assert (d.DIRECTION_UNSPECIFIED, d.TX, d.RX) == (0, 1, 2)
    m = auvlog_pb2.Guidance.Mode
    assert (m.MODE_UNSPECIFIED, m.HEADING, m.LOS, m.CTE, m.DONE) == (0, 1, 2, 3, 4)


def test_every_field_of_every_auvlog_channel_is_documented() -> None:
    for spec in channels.CHANNELS.values():
        documented = [f.name for f in spec.fields]
        assert len(documented) == len(set(documented)), spec.topic
        if spec.message_class.DESCRIPTOR.full_name.startswith("auvlog."):
            top = [f.name for f in spec.message_class.DESCRIPTOR.fields]
            assert [n for n in documented if "." not in n] == top, spec.topic
        assert all(f.units and f.description for f in spec.fields), spec.topic
    assert {s.writer for s in channels.CHANNELS.values()} == set(channels.WRITERS)
    assert all(t.startswith("/plant/") for t in channels.topics_of("plant"))
    assert all(t.startswith("/controller/") for t in channels.topics_of("controller"))


def test_docs_channels_md_is_generated_from_the_registry() -> None:
    text = (ROOT / "docs" / "channels.md").read_text()
    assert text == channels.render_markdown(), (
        "docs/channels.md is stale: python -m auvlog.channels > docs/channels.md"
    )
    assert "run_epoch_ns + round(t_sim_s * 1e9)" in text


def test_generated_module_matches_regeneration(tmp_path: Path) -> None:
    if importlib.util.find_spec("grpc_tools") is None:
        pytest.skip("grpc_tools not installed (dev tool: pip install --no-deps "
                    "grpcio-tools==1.66.2)")
    # the generator of this interpreter (the one find_spec saw), not regen.sh's default
    # .venv/bin/python, which a worktree or an installed checkout may not have
    res = subprocess.run(["bash", str(PROTO / "regen.sh"), str(tmp_path)], capture_output=True,
                         text=True, timeout=120, env={**os.environ, "PYTHON": sys.executable})
    assert res.returncode == 0, res.stderr
    fresh = (tmp_path / "auvlog_pb2.py").read_text()
    committed = (PROTO / "auvlog_pb2.py").read_text()
    if "Protobuf Python Version: 5.27.2" not in fresh:
        # another grpcio-tools: the header differs, the schema itself must not
        start = committed.index("AddSerializedFile(")
        end = committed.index("\n", start)
        assert fresh[fresh.index("AddSerializedFile("):].startswith(committed[start:end])
    else:
        assert fresh == committed, "auvlog_pb2.py is stale: run auvlog/proto/regen.sh"
