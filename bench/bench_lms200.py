"""LMS200: telegrams parsed per second by the stream reader, scans per second from the driver.

Prints each figure beside its target and writes them to ``bench/results/bench_lms200.json``:
parsing under 1% of a core at 75 scans/s; a line flooded with frame starts costing under
10% of a core at 38400 baud, and what the same flood costs at 500000, each beside the same
reader checking each frame start with a byte-by-byte CRC (the baseline: what the CRC's
position table saves, most at the fastest line rate); and the driver
delivering at least 95% of the line's own limit (bytes per telegram x 10 bits / baud; in
continuous mode the mirror's 75 Hz caps it too). Exits 1 on a miss. Runs in about 50 s.
"""

from __future__ import annotations

import argparse
import random
import sys
import time

from _results import write

from protocol.headers import LaserData
from protocol.lms200.reader import StreamReader
from protocol.lms200.replies import MeasuredValues
from protocol.lms200.telegram import MIRROR_PERIOD_S, Telegram, wire_time_s
from server.lms200.driver import LMS200Driver
from server.lms200.emulator import LMS200Emulator

SCANS_PER_S = 75.0


def _shift(register: int) -> int:
    register = register << 1
    return (register ^ 0x8005 if register & 0x10000 else register) & 0xFFFF


_SHIFTED = tuple(_shift(value) for value in range(0x10000))


def bytewise_crc16(data: bytes | bytearray) -> int:
    """The baseline: the LMS200 CRC one Python step per byte (a table of the shifted register)."""
    register = previous = 0
    for byte in data:
        register = _SHIFTED[register] ^ (previous << 8 | byte)
        previous = byte
    return register


def _scan(rng: random.Random) -> LaserData:
    return LaserData(tuple(rng.randint(100, 8000) for _ in range(181)))


def bench_reader(count: int) -> dict[str, float]:
    rng = random.Random(1)
    telegrams = [MeasuredValues.from_laser_data(_scan(rng)).to_telegram() for _ in range(50)]
    stream = b"".join(telegrams[i % 50].build() for i in range(count))
    reader = StreamReader()
    started = time.process_time()
    delivered: list[Telegram] = []
    for offset in range(0, len(stream), 4096):
        delivered += [
            e for e in reader.feed(stream[offset : offset + 4096]) if isinstance(e, Telegram)
        ]
    framing_s = time.process_time() - started
    assert len(delivered) == count
    started = time.process_time()
    for telegram in delivered:
        MeasuredValues.from_telegram(telegram).to_laser_data()
    decoding_s = time.process_time() - started
    framed_rate = count / framing_s
    full_rate = count / (framing_s + decoding_s)
    print(f"stream reader: {framed_rate:,.0f} telegrams/s framed + CRC-checked")
    print(f"  with decoding to the 181-sample LaserData: {full_rate:,.0f} scans/s")
    share = SCANS_PER_S / full_rate * 100
    print(
        f"  CPU at {SCANS_PER_S:g} scans/s: {share:.2f}% of a core (target < 1%)"
        f" {'OK' if share < 1 else 'MISSED'}"
    )
    return {"framed_per_s": round(framed_rate), "scans_per_s": round(full_rate), "share": share}


FLOODS = {
    "02 80 2C 03 (LEN 812)": bytes.fromhex("02802c03"),
    "02 80 2C 03 B0 (LEN 812, a reply code)": bytes.fromhex("02802c03b0"),
}
"""Frame starts an attacker or a broken line repeats: each claims the longest telegram."""


def _flood_cpu_s(reader: StreamReader, line: bytes, chunk: int) -> float:
    started = time.process_time()
    for offset in range(0, len(line), chunk):
        reader.feed(line[offset : offset + chunk])
    return time.process_time() - started


READ_EVERY_S = 0.002
"""The flooded reader takes what the line carried in this long: 8 bytes at 38400 baud."""


def bench_noisy_line(baud: int, seconds: float) -> tuple[float, float]:
    """The worst flood's share of a core, with the table CRC and with the byte loop."""
    line_bytes = int(baud / 10 * seconds)
    chunk = max(1, round(baud / 10 * READ_EVERY_S))
    worst = (0.0, 0.0)
    for name, pattern in FLOODS.items():
        line = (pattern * (line_bytes // len(pattern) + 1))[:line_bytes]
        fast = _flood_cpu_s(StreamReader(), line, chunk) / seconds * 100
        baseline = _flood_cpu_s(StreamReader(checksum=bytewise_crc16), line, chunk) / seconds * 100
        print(
            f"flood {name} at {baud} baud, {chunk}-byte reads: {fast:.2f}% of a core; "
            f"byte-by-byte CRC {baseline:.2f}% ({baseline / max(fast, 1e-9):.1f}x) "
            + (f"(target < 10%) {'OK' if fast < 10 else 'MISSED'}" if baud == 38400 else "")
        )
        worst = max(worst, (fast, baseline))
    return worst


def _scans_and_stamp(driver: LMS200Driver) -> tuple[int, float]:
    """The scans delivered so far and when the latest was measured, read together: a rate
    between two such marks has no window-phase error (one scan is 2% of 5 s at 38400 baud)."""
    while True:
        before = driver.latest()
        count = driver.stats()["scans"]
        after = driver.latest()
        if before is not None and after is not None and before.stamp == after.stamp:
            return int(count), after.stamp


def bench_driver(baud: int, mode: str, seconds: float) -> tuple[float, float]:
    """Scans per second delivered and the limit of the line (or the mirror) here."""
    link = f"/tmp/bench-lms200-{baud}-{mode}"
    frame_bytes = MeasuredValues.from_laser_data(_scan(random.Random(2))).to_telegram().size
    wire_limit = 1 / wire_time_s(frame_bytes, baud)
    if mode == "poll":
        # Each scan also costs the ACK byte before the reply. (The host's 8-byte request
        # travels the other way; a pty does not delay it, so it is not counted.)
        limit = 1 / wire_time_s(frame_bytes + 1, baud)
        what = "ACK + reply on the wire"
    else:
        limit = min(wire_limit, 1 / MIRROR_PERIOD_S)
        what = "wire" if wire_limit < 1 / MIRROR_PERIOD_S else "mirror (75 Hz)"
    with (
        LMS200Emulator(link=link, baud=9600),
        LMS200Driver(f"{link}?target_baud={baud}&mode={mode}") as driver,
    ):
        driver.wait_for_scan(2.0)
        time.sleep(0.5)
        first, started = _scans_and_stamp(driver)
        cpu = time.process_time()
        time.sleep(seconds)
        last, ended = _scans_and_stamp(driver)
        rate = (last - first) / (ended - started)
        cpu_share = (time.process_time() - cpu) / seconds * 100
    ratio = rate / limit * 100
    print(
        f"driver {mode} at {baud} baud: {rate:.2f} scans/s; wire limit "
        f"{wire_limit:.2f}/s ({frame_bytes} B x 10 bit / {baud}); limit here: {what} "
        f"{limit:.2f}/s -> {ratio:.1f}% (target >= 95%) {'OK' if ratio >= 95 else 'MISSED'}"
    )
    print(f"  process CPU (driver + emulator): {cpu_share:.1f}% of a core")
    return rate, limit


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seconds", type=float, default=5.0, help="per driver run")
    parser.add_argument("--telegrams", type=int, default=5000)
    args = parser.parse_args()
    reader = bench_reader(args.telegrams)
    floods = {baud: bench_noisy_line(baud, args.seconds) for baud in (38400, 500000)}
    drivers = {
        f"{mode} {baud}": bench_driver(baud, mode, args.seconds)
        for baud, mode in ((38400, "continuous"), (500000, "continuous"), (500000, "poll"))
    }
    delivered = {run: rate / limit * 100 for run, (rate, limit) in drivers.items()}
    met = (
        reader["share"] < 1
        and floods[38400][0] < 10
        and all(share >= 95 for share in delivered.values())
    )
    write(
        "bench_lms200",
        figure=f"parsing {reader['share']:.2f}% of a core at 75 scans/s; a flood "
        f"{floods[38400][0]:.1f}% of a core at 38400 baud, {floods[500000][0]:.1f}% at "
        f"500000; driver {min(delivered.values()):.1f}% of the line's limit at worst",
        baseline=f"byte-by-byte CRC under the same flood: {floods[38400][1]:.1f}% at 38400 "
        f"baud, {floods[500000][1]:.1f}% at 500000",
        target="parsing < 1%, a flood at 38400 baud < 10% of a core, driver >= 95% of the limit",
        met=met,
        figures={
            "telegrams framed per s": reader["framed_per_s"],
            "scans decoded per s": reader["scans_per_s"],
            "parsing at 75 scans/s, % of a core": round(reader["share"], 2),
            **{f"flood at {b} baud, % of a core": round(f, 2) for b, (f, _) in floods.items()},
            **{f"driver {run}, scans/s": round(drivers[run][0], 2) for run in drivers},
            **{f"driver {run}, % of the limit": round(d, 1) for run, d in delivered.items()},
        },
        baselines={
            **{
                f"flood at {b} baud, byte-by-byte CRC, % of a core": round(slow, 2)
                for b, (_, slow) in floods.items()
            },
            **{f"limit {run}, scans/s": round(drivers[run][1], 2) for run in drivers},
        },
    )
    return 0 if met else 1


if __name__ == "__main__":
    sys.exit(main())
