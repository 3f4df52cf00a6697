"""The checkpoint logs: what survives a kill, what is refused, what is read back."""

from __future__ import annotations

import dataclasses

from pipeline.model.params import Params
from pipeline.run.checkpoints import Checkpoints, checkpointed


def record(run_id: str, value: float) -> dict:
    return {"run": {"run_id": run_id, "npl": value, "success": True}, "events": {"t": [0.0, value]},
            "compute_s": 0.01}


def test_records_read_back_in_the_asked_order_across_sessions(tmp_path):
    a = Checkpoints(tmp_path, "fp")
    for i in range(3):
        a.append(record(f"r{i}", i + 0.5))
    a.close()
    b = Checkpoints(tmp_path, "fp")
    assert [r["run"]["run_id"] for r in b.scan()] == ["r0", "r1", "r2"]
    b.append(record("r3", float("nan")))
    got = b.read(["r3", "r0", "r2"])
    b.close()
    assert [r["run"]["run_id"] for r in got] == ["r3", "r0", "r2"]
    assert got[1]["events"]["t"] == [0.0, 0.5] and got[0]["run"]["npl"] != got[0]["run"]["npl"]  # NaN kept
    assert len(list(tmp_path.glob("*.msgpack"))) == 2  # one log per session


def test_a_torn_last_record_and_another_fingerprint_are_not_finished(tmp_path):
    a = Checkpoints(tmp_path, "fp")
    a.append(record("r0", 1.0))
    a.append(record("r1", 2.0))
    a.close()
    log = next(tmp_path.glob("*.msgpack"))
    data = log.read_bytes()
    log.write_bytes(data[: len(data) - 10])  # a kill in the middle of the second record
    other = Checkpoints(tmp_path, "other")
    other.append(record("r2", 3.0))
    other.close()
    c = Checkpoints(tmp_path, "fp")
    assert [r["run"]["run_id"] for r in c.scan()] == ["r0"]
    assert "r1" not in c and "r2" not in c


def test_a_redone_run_is_read_from_its_newest_record(tmp_path):
    a = Checkpoints(tmp_path, "fp")
    a.append(record("r0", 1.0))
    list(a.scan())
    a.append(record("r0", 2.0))
    assert a.read(["r0"])[0]["run"]["npl"] == 2.0


def test_checkpointed_lists_the_runs_of_a_study_directory(tmp_path):
    a = Checkpoints(tmp_path / ".checkpoints", "fp")
    a.append(record("r0", 1.0))
    a.append(record("r1", 1.0))
    a.close()
    assert checkpointed(tmp_path) == ["r0", "r1"]
    assert checkpointed(tmp_path / "nowhere") == []


def test_params_as_dict_is_dataclasses_asdict():
    p = Params(k3=32, policy="annealed", variant="printed")
    assert p.as_dict() == dataclasses.asdict(p)
    assert list(p.as_dict()) == [f.name for f in dataclasses.fields(Params)]
