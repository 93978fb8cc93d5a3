"""``decoder_hits_per_s``: stream decoder throughput (DESIGN.md s.8 target: >= 2e6 hits/s).

Ours: :class:`StreamDecoder` fed the stream in 64 KiB chunks (as a TCP reader sees it), with
every record validated. Reference: a plain ``struct``/numpy decoder of the same bytes that does
the same validation (nhits, detector, position, energy, time window) record by record, but no
resynchronisation (the stream is clean, so its answer must be identical -- checked).
"""

from __future__ import annotations

import struct

import numpy as np

from gamma_loc.eval.bench import Benchmark, BenchResult, median_time
from gamma_loc.listmode import HIT_DTYPE
from gamma_loc.polaris.codec import DecoderConfig, StreamDecoder, encode_hits

CHUNK = 1 << 16


def make_stream(n_events: int, seed: int = 0) -> tuple[bytes, int]:
    """A realistic stream: 1-4 hits per event (mean ~2), hits inside the crystal."""
    rng = np.random.default_rng(seed)
    counts = rng.choice([1, 2, 3, 4], n_events, p=[0.4, 0.35, 0.17, 0.08])
    n = int(counts.sum())
    hits = np.zeros(n, HIT_DTYPE)
    hits["event"] = np.repeat(np.arange(n_events), counts)
    hits["t"] = np.repeat(np.cumsum(rng.exponential(1e-4, n_events)), counts)
    hits["x"] = rng.uniform(-0.01, 0.01, n)
    hits["y"] = rng.uniform(-0.01, 0.01, n)
    hits["z"] = rng.uniform(-0.0075, 0.0075, n)
    hits["energy"] = rng.uniform(20.0, 1500.0, n)
    return encode_hits(hits), n


def decode_ours(data: bytes) -> np.ndarray:
    dec = StreamDecoder()
    parts = [dec.feed(data[i : i + CHUNK]) for i in range(0, len(data), CHUNK)]
    parts.append(dec.flush())
    return np.concatenate(parts)


def decode_reference(data: bytes, cfg: DecoderConfig | None = None) -> np.ndarray:
    """Record-by-record struct decoder with the same checks (plain Python + numpy)."""
    cfg = cfg or DecoderConfig()
    hx, hy, hz = (h + cfg.margin for h in cfg.half_size)
    e_lo, e_hi = cfg.energy_min_kev * 1000, cfg.energy_max_kev * 1000
    back, fwd = cfg.time_back_tolerance_s / 1e-8, cfg.time_forward_max_s / 1e-8
    hit_fmt = struct.Struct(">Biiii")
    rows, p, ev, last = [], 0, 0, None
    unpack_q = struct.Struct(">Q").unpack_from
    while p < len(data):
        n = data[p]
        if n == 122:
            k = data[p + 1]
            p += 2 + 8 * k
            continue
        (ticks,) = unpack_q(data, p + 1)
        rec = [hit_fmt.unpack_from(data, p + 9 + 17 * i) for i in range(n)]
        p += 9 + 17 * n
        ok = all(
            d <= cfg.max_detector
            and abs(x * cfg.xy_unit) <= hx
            and abs(y * cfg.xy_unit) <= hy
            and abs(z * cfg.z_unit) <= hz
            and e_lo <= e <= e_hi
            for d, x, y, z, e in rec
        )
        if last is not None and not (last - back <= ticks <= last + fwd):
            ok = False
        if not ok:
            continue
        last = max(last or ticks, ticks)
        for d, x, y, z, e in rec:
            rows.append((ev, ticks * 1e-8, x * 1e-6, y * 1e-6, z * cfg.z_unit, e * 1e-3, d))
        ev += 1
    return np.array(rows, dtype=HIT_DTYPE)


def run(quick: bool) -> BenchResult:
    data, n_hits = make_stream(20_000 if quick else 500_000)
    ref_data, ref_hits = make_stream(5_000 if quick else 50_000, seed=1)
    # Same answer on the same bytes (outside the timed region).
    ours_ref = decode_ours(ref_data)
    theirs = decode_reference(ref_data)
    if ours_ref.size != theirs.size or not np.allclose(ours_ref["x"], theirs["x"]):
        raise AssertionError("decoder and reference disagree on a clean stream")
    t_ours = median_time(lambda: decode_ours(data), repeats=3 if quick else 5)
    t_ref = median_time(lambda: decode_reference(ref_data), repeats=1 if quick else 3)
    return BenchResult(
        name="decoder_hits_per_s",
        value=n_hits / t_ours,
        unit="1/s",
        reference_value=ref_hits / t_ref,
        target=2e6,
        note=f"{n_hits} hits ({len(data) / 1e6:.1f} MB) in 64 KiB chunks; reference: struct "
        f"loop on {ref_hits} hits",
    )


BENCHMARKS = [Benchmark("decoder_hits_per_s", run)]
