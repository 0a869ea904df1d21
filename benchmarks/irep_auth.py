"""What the shared key costs on the IREP servo path: the HMAC-SHA256 tag of every datagram.

Per datagram, the packing (`irep_proto.pack_state` / `pack`) and the checking
(`unpack` + `verify`) of the two datagrams of every control period, STATE (server ->
client, 6 joints, 198 bytes with the tag) and SERVO_JP (client -> server, 94 bytes), on
a keyed link; anchor, same run: the same datagrams on an unkeyed link (no tag, no check).
Best of 60 short timeit repeats. Each side of the link seals one and checks one datagram
per period, so the key adds (keyed - unkeyed) per side per period; target: at most 1 % of
the IREP's 1 ms period (10 us).

    .venv/bin/python benchmarks/irep_auth.py [--quick]
"""
import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
import argparse  # noqa: E402
import secrets  # noqa: E402
import sys  # noqa: E402
import timeit  # noqa: E402
from pathlib import Path  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from _verdict import check, finish  # noqa: E402

from hw_interfaces.transports import irep_proto as P  # noqa: E402

N = 6
PERIOD = 1e-3  # s, the IREP's servo period


def _best(fn, number: int) -> float:
    """Seconds per call, best of 60 short repeats (on a loaded machine the best short
    window is the one least disturbed by other processes)."""
    return min(timeit.repeat(fn, number=number, repeat=60)) / number


def side_costs(key, number: int) -> dict:
    """Seconds per datagram: pack and check of a STATE and of a SERVO_JP, with `key` (a
    session Key) or unkeyed (None)."""
    q, qd, w = np.linspace(-1, 1, N), np.zeros(N), np.arange(6.0)
    token = P.session_token(P.new_nonce(), P.new_nonce())
    setpoint = q.astype(">f8").tobytes()
    state = P.pack_state(N, 7, token, 1.0, P.ST_ENABLED, 3, q, qd, w, key)
    servo = P.pack(P.SERVO_JP, N, 7, token, 1.0, setpoint, key)

    def check(data):
        m = P.unpack(data)
        assert m.session == token and (key is None or P.verify(data, key))
        return m

    check(state), check(servo)  # the outputs are what the other side expects
    return {
        "pack_state": _best(lambda: P.pack_state(N, 7, token, 1.0, P.ST_ENABLED, 3, q, qd, w, key),
                            number),
        "check_state": _best(lambda: check(state), number),
        "pack_servo": _best(lambda: P.pack(P.SERVO_JP, N, 7, token, 1.0, setpoint, key), number),
        "check_servo": _best(lambda: check(servo), number),
        "bytes_state": len(state), "bytes_servo": len(servo),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    a = ap.parse_args()
    number = 300 if a.quick else 1500
    key = P.session_key(P.shared_key(secrets.token_bytes(32)), P.new_nonce(), P.new_nonce())
    keyed, plain = side_costs(key, number), side_costs(None, number)
    print(f"IREP datagrams ({N} joints), us per datagram: keyed / unkeyed (added)")
    for k in ("pack_state", "check_state", "pack_servo", "check_servo"):
        print(f"  {k:12s} {keyed[k] * 1e6:7.2f} / {plain[k] * 1e6:7.2f}   "
              f"(+{(keyed[k] - plain[k]) * 1e6:.2f})")
    # per period: the server packs a STATE and checks a SERVO_JP, the client the reverse
    server = keyed["pack_state"] + keyed["check_servo"]
    client = keyed["pack_servo"] + keyed["check_state"]
    server0 = plain["pack_state"] + plain["check_servo"]
    client0 = plain["pack_servo"] + plain["check_state"]
    added = max(server - server0, client - client0)
    print(f"  per period and side: server {server * 1e6:.2f} us (unkeyed {server0 * 1e6:.2f}), "
          f"client {client * 1e6:.2f} us (unkeyed {client0 * 1e6:.2f}); the key adds "
          f"{added * 1e6:.2f} us per side per {PERIOD * 1e3:g} ms period "
          f"({100 * added / PERIOD:.2f} %)")
    per_datagram = {k: keyed[k] for k in ("pack_state", "check_state", "pack_servo", "check_servo")}
    finish({"benchmark": "irep_auth", "ours": max(server, client),
            "anchor": max(server0, client0), "unit": "s",
            "ratio": max(server0, client0) / max(server, client),
            "added_per_period": added, "added_fraction": added / PERIOD,
            "keyed_per_datagram": per_datagram,
            "bytes": {"state": keyed["bytes_state"], "servo_jp": keyed["bytes_servo"]}},
           [check("key's cost per side per IREP period (fraction of 1 ms)", added / PERIOD, "<=",
                  0.01)])


if __name__ == "__main__":
    main()
