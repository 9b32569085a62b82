"""CAN gateway benchmark on python-can's virtual bus; writes JSON.

    python benchmarks/can_bench.py --out can_bench.json [--duration 10]
    python -m intarder_ros.can.bench --out can_bench.json

or `from intarder_ros.can.bench import run; run(out_path, duration_s)` (what
`intarder bench can` can call; benchmarks/can_bench.py is a thin wrapper).

Figures:
- per TX message: cycle-time error (interval minus configured period) p50 /
  p99 of its magnitude [ms], mean period, frame count, both roles running on
  one virtual channel while a caller thread updates and reads them at 1 kHz
  (what the ROS gateway node does);
- encode and decode time per frame [us] for every DBC message, and the
  role's whole receive path per frame (decode, checks, bookkeeping);
- process CPU during the run (fraction of one core), and the receive-path CPU
  a saturated 250 kbit/s bus would cost (about 1,850 extended frames/s).

Timestamps are the virtual bus's send times (time.time() in bus.send), so
the cycle error is python-can's send-thread timing; on SocketCAN the kernel
BCM does the timing instead.
"""
from __future__ import annotations

import argparse
import math
import os
import platform
import statistics
import sys
import threading
import time
import uuid
from pathlib import Path

import can
import cantools

from ..benchjson import write_bench_json
from .dbc import load as load_codec
from .j1939 import pgn_of
from .roles import EcuSide, PlantSide

# bits of a classic CAN 2.0B data frame with 8 data bytes, before bit stuffing:
# SOF 1, ID 11+18, SRR/IDE/RTR 3, r1/r0 2, DLC 4, data 64, CRC 15+1, ACK 2, EOF 7, IFS 3
EXT_FRAME_BITS = 131
STUFF_FACTOR = 1.1  # typical bit stuffing overhead (worst case about 1.2)


def _pct(xs, q):
    if not xs:
        return None
    xs = sorted(xs)
    k = min(len(xs) - 1, max(0, math.ceil(q / 100.0 * len(xs)) - 1))
    return xs[k]


def _time_per_call_us(fn, n):
    fn()  # warm up
    best = math.inf
    for _ in range(3):
        t = time.perf_counter()
        for _ in range(n):
            fn()
        best = min(best, (time.perf_counter() - t) / n)
    return best * 1e6


def codec_timings(n: int = 2000) -> dict:
    """Encode / decode time per frame [us] for every message of the DBC."""
    codec = load_codec()
    out = {}
    for name in codec.names:
        msg = codec.message(name)
        values = {s.name: (s.minimum + s.maximum) / 2 for s in msg.signals if s.length >= 8}
        data = codec.encode(name, values)
        can_id = codec.frame_id(name)
        out[name] = {
            "encode_us": round(_time_per_call_us(lambda name=name, values=values: codec.encode(name, values), n), 2),
            "decode_us": round(_time_per_call_us(lambda can_id=can_id, data=data: codec.decode(can_id, data), n), 2),
        }
    return out


def rx_path_us(n: int = 5000) -> float:
    """The EcuSide receive path per frame [us] (a role fed directly, not started)."""
    codec = load_codec()
    bus = can.Bus(interface="virtual", channel=f"bench-rx-{uuid.uuid4().hex[:6]}")
    try:
        ecu = EcuSide(bus)
        frames = [can.Message(arbitration_id=codec.frame_id(name), is_extended_id=True,
                              data=codec.encode(name, {}), timestamp=time.time())
                  for name in ("ETC1", "EEC1", "CCVS1", "EBC1", "ETC2")]
        k = [0]

        def one():
            ecu.on_message_received(frames[k[0] % len(frames)])
            k[0] += 1

        return _time_per_call_us(one, n)
    finally:
        bus.shutdown()


def cycle_run(duration_s: float, caller_hz: float = 1000.0) -> dict:
    """Both roles and a 1 kHz caller on one virtual channel; per-message timing and CPU."""
    channel = f"bench-{uuid.uuid4().hex[:6]}"
    b_plant = can.Bus(interface="virtual", channel=channel)
    b_ecu = can.Bus(interface="virtual", channel=channel)
    sniff = can.Bus(interface="virtual", channel=channel)
    frames: list[can.Message] = []
    notifier = can.Notifier(sniff, [frames.append], timeout=0.05)
    plant, ecu = PlantSide(b_plant), EcuSide(b_ecu)
    stop = threading.Event()
    calls = [0]

    def caller():
        period = 1.0 / caller_hz
        t_next = time.perf_counter()
        k = 0
        while not stop.is_set():
            k += 1
            x = 0.5 + 0.5 * math.sin(k * 1e-3)
            plant.update(speed_mps=20 * x, driveshaft_rad_s=100 * x, engine_rad_s=150 * x, gear=12,
                         coolant_degC=80 + 10 * x, brake_pedal=0.1 * x, ntc_ohm=1000 + 500 * x)
            ecu.update(ip_A=1.2 * x, ib=1 if x > 0.5 else 0, actual_braking_pct=80 * x,
                       intended_braking_pct=80 * x, max_available_pct=100)
            plant.command()
            ecu.inputs()
            calls[0] += 1
            t_next += period
            delay = t_next - time.perf_counter()
            if delay > 0:
                time.sleep(delay)

    try:
        plant.start()
        ecu.start()
        th = threading.Thread(target=caller, daemon=True)
        time.sleep(0.5)  # settle
        frames.clear()
        wall0, cpu0 = time.perf_counter(), time.process_time()
        th.start()
        time.sleep(duration_s)
        wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
        stop.set()
        th.join()
        st_plant, st_ecu = plant.status(), ecu.status()
    finally:
        plant.stop()
        ecu.stop()
        notifier.stop()
        for b in (b_plant, b_ecu, sniff):
            b.shutdown()

    codec = load_codec()
    plans = {**{i: ("plant", p) for i, p in plant.tx_plan().items()}, **{i: ("ecu", p) for i, p in ecu.tx_plan().items()}}
    per_msg = {}
    total_rate = 0.0
    for can_id, (role, period) in sorted(plans.items()):
        ts = [m.timestamp for m in frames if m.arbitration_id == can_id]
        d = [b - a for a, b in zip(ts, ts[1:])]
        err = [abs(x - period) * 1e3 for x in d]
        name = codec.by_pgn(pgn_of(can_id)).name
        per_msg[f"{name}@0x{can_id & 0xFF:02X}"] = {
            "id": f"0x{can_id:08X}", "role": role, "period_ms": round(period * 1e3, 3), "frames": len(ts),
            "mean_period_ms": round(statistics.fmean(d) * 1e3, 4) if d else None,
            "abs_error_ms_p50": round(_pct(err, 50), 4) if err else None,
            "abs_error_ms_p99": round(_pct(err, 99), 4) if err else None,
            "abs_error_ms_max": round(max(err), 4) if err else None,
        }
        total_rate += 1.0 / period
    return {
        "duration_s": round(wall, 3),
        "caller_hz_achieved": round(calls[0] / wall, 1),
        "messages": per_msg,
        "frames_per_s": round(len(frames) / wall, 1),
        "configured_frames_per_s": round(total_rate, 1),
        "bus_load_pct_at_250kbit": round(100 * total_rate * EXT_FRAME_BITS * STUFF_FACTOR / 250e3, 1),
        "process_cpu_fraction_of_one_core": round(cpu / wall, 3),
        "status_after": {"plant": [int(st_plant.level), st_plant.message], "ecu": [int(st_ecu.level), st_ecu.message]},
    }


def run(out_path: str | Path | None = None, duration_s: float = 10.0) -> dict:
    """Run all figures, write them to `out_path` as JSON (if given) and return them."""
    result = {
        "benchmark": "can",
        "interface": "virtual",
        "python": platform.python_version(),
        "python_can": can.__version__,
        "cantools": cantools.__version__,
        "machine": {"cpus": os.cpu_count(), "platform": platform.platform(terse=True),
                    "loadavg_1min_at_start": round(os.getloadavg()[0], 2)},
        "codec_us": codec_timings(),
    }
    enc = [v["encode_us"] for v in result["codec_us"].values()]
    dec = [v["decode_us"] for v in result["codec_us"].values()]
    result["codec_us_median"] = {"encode_us": statistics.median(enc), "decode_us": statistics.median(dec)}
    rx = rx_path_us()
    saturated = 250e3 / (EXT_FRAME_BITS * STUFF_FACTOR)
    result["rx_path"] = {
        "us_per_frame": round(rx, 2),
        "saturated_250kbit_frames_per_s": round(saturated),
        "cpu_fraction_of_one_core_at_saturation": round(rx * 1e-6 * saturated, 3),
    }
    result["cycle"] = cycle_run(duration_s)
    if out_path is not None:
        write_bench_json(result, out_path)
    return result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--duration", type=float, default=10.0, help="length of the timing run [s]")
    args = ap.parse_args(argv)
    res = run(args.out, args.duration)
    c = res["cycle"]
    print(f"wrote {args.out}: CPU {c['process_cpu_fraction_of_one_core']:.2f} core, "
          f"{c['frames_per_s']} frames/s, decode median {res['codec_us_median']['decode_us']} us")
    return 0


if __name__ == "__main__":
    sys.exit(main())
