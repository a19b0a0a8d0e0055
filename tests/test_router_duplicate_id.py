"""Two runtimes started with one crane id behind one `crane router`, on loopback: what the
operator's tools do with the duplicate. A module of its own, so that the three-crane yard of
tests/test_router.py is down before these two runtimes and their router start."""

import json
import time

import pytest
from test_router import Router, Runtime, crane

zenoh = pytest.importorskip("zenoh")


def test_two_runtimes_with_one_crane_id_both_take_the_estop_and_nothing_else(tmp_path):
    """Found by attack: two runtimes started with the same crane id behind one router. Zenoh
    routed each query to one of them and consolidated the replies by key, so `crane estop`
    stopped one controller and said "e-stop" while the other went on driving its valves; a
    path start reached one at random. Now an e-stop goes to every runtime on the keys and says
    how many took it; a status from two is an error; any other command is refused."""
    rts = []
    for name in ("a", "b"):  # each its own folder: the same id, the same file names
        (tmp_path / name).mkdir()
        rts.append(Runtime(tmp_path / name, "twin"))
    deadline = time.monotonic() + 180
    for rt in rts:
        rt.wait_ready(deadline)
    router = Router(rts)
    try:
        deadline = time.monotonic() + 60
        while True:  # the router links to both
            r = crane("status", "--id", "twin", "--connect", router.ep)
            if "2 runtimes answer as crane twin" in r.stderr or time.monotonic() > deadline:
                break
            time.sleep(0.5)
        assert r.returncode == 1 and "2 runtimes answer as crane twin" in r.stderr, r.stderr
        r = crane("path", "start", "demo", "--id", "twin", "--connect", router.ep)
        assert r.returncode == 1 and "path_start refused" in r.stderr, r.stdout + r.stderr
        for rt in rts:  # each one at its own endpoint: neither started the path
            s = crane("status", "--id", "twin", "--connect", rt.ep, "--json")
            assert s.returncode == 0 and json.loads(s.stdout)["state"] == "IDLE", s.stdout
        r = crane("estop", "--id", "twin", "--connect", router.ep)
        assert r.returncode == 0 and "2 of 2 took the e-stop" in r.stdout, r.stdout + r.stderr
        for rt in rts:
            s = crane("status", "--id", "twin", "--connect", rt.ep, "--json")
            assert json.loads(s.stdout)["state"] == "ESTOP", s.stdout
    finally:
        router.stop()
        for rt in rts:
            rt.stop()
