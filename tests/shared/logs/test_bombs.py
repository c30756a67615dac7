"""Decompression bombs: chunks that claim, or inflate to, far more than a log may hold are
refused with DecompressionLimitError (bad input, exit code 3), without allocating what they
claim; honest logs still read whole."""

from __future__ import annotations

import struct
import tracemalloc
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader

from shared.errors import InvalidInputError
from shared.logs import (
    DecompressionLimitError,
    DecompressionLimits,
    LogError,
    LogWriter,
    inspect_log,
    iter_messages,
    read_log,
    salvage,
)
from shared.logs.container import McapFile
from tests.shared.logs import bombs
from tests.shared.logs.bombs import GiB, KiB, MiB, TiB
from tests.shared.logs.builders import T0, imu_sample, radar_frame

READERS = [
    pytest.param(read_log, id="read_log"),
    pytest.param(lambda p: list(iter_messages(p)), id="iter_messages"),
    pytest.param(inspect_log, id="inspect_log"),
    pytest.param(lambda p: salvage(p, p.with_suffix(".out")), id="salvage"),
]
#: Far below any bomb's claim, far above what refusing one needs.
PEAK_BOUND = 48 * MiB


@pytest.fixture(scope="module")
def gib_zstd() -> bytes:
    """1 GiB of zeros as one zstd frame (about 33 KB)."""
    return bombs.zstd_zeros(GiB)


@pytest.fixture(scope="module")
def lz4_256mib() -> bytes:
    """256 MiB of zeros as one lz4 frame (about 1 MiB)."""
    return bombs.lz4_zeros(256 * MiB)


def refused(path: Path, reader: Callable[[Path], Any]) -> tuple[DecompressionLimitError, int]:
    """The error ``reader`` raises on ``path`` and the peak of Python allocations meanwhile."""
    tracemalloc.start()
    try:
        with pytest.raises(DecompressionLimitError) as err:
            reader(path)
        _, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    assert isinstance(err.value, LogError)
    assert isinstance(err.value, InvalidInputError)
    assert err.value.exit_code == 3
    assert str(err.value).startswith(f"{path}: chunk at offset ")
    return err.value, peak


def written(tmp_path: Path, name: str, data: bytes) -> Path:
    path = tmp_path / name
    path.write_bytes(data)
    return path


@pytest.mark.parametrize("reader", READERS)
def test_a_107_byte_log_whose_chunk_claims_a_tebibyte_is_refused_before_decompressing(
    tmp_path: Path, reader: Callable[[Path], Any]
) -> None:
    data = bombs.tiny_claim_bomb(TiB)
    assert len(data) == 107
    err, peak = refused(written(tmp_path, "tiny.mcap", data), reader)
    assert f"claims {TiB} bytes decompressed" in str(err)
    assert peak < PEAK_BOUND


@pytest.mark.parametrize("claimed", [GiB, MiB], ids=["honest_claim", "claims_1MiB"])
def test_a_gibibyte_zstd_bomb_is_refused_without_inflating_it(
    tmp_path: Path, gib_zstd: bytes, claimed: int
) -> None:
    data = bombs.MAGIC + bombs.header() + bombs.chunk(gib_zstd, "zstd", claimed)
    assert len(data) < 40 * KiB
    err, peak = refused(written(tmp_path, "bomb.mcap", data), read_log)
    if claimed == GiB:
        assert f"claims {GiB} bytes decompressed, over the {32 * MiB}-byte bound" in str(err)
    else:
        assert f"decompresses past the {MiB} bytes its header claims" in str(err)
    assert peak < PEAK_BOUND


@pytest.mark.parametrize("claimed", [256 * MiB, MiB], ids=["honest_claim", "claims_1MiB"])
def test_an_lz4_bomb_is_refused_without_inflating_it(
    tmp_path: Path, lz4_256mib: bytes, claimed: int
) -> None:
    data = bombs.MAGIC + bombs.header() + bombs.chunk(lz4_256mib, "lz4", claimed)
    err, peak = refused(written(tmp_path, "bomb.mcap", data), read_log)
    assert "claims" in str(err) or "decompresses past" in str(err)
    assert peak < PEAK_BOUND


@pytest.mark.parametrize("compression", ["zstd", "lz4"])
@pytest.mark.parametrize("reader", READERS)
def test_a_cut_log_ending_inside_a_bomb_chunk_is_refused_not_salvaged(
    tmp_path: Path,
    gib_zstd: bytes,
    lz4_256mib: bytes,
    compression: str,
    reader: Callable[[Path], Any],
) -> None:
    payload = gib_zstd if compression == "zstd" else lz4_256mib
    whole = bombs.MAGIC + bombs.header() + bombs.chunk(payload, compression, MiB)
    path = written(tmp_path, "cut.mcap", whole[:-100])  # the scan meets a partial chunk
    err, peak = refused(path, reader)
    assert f"decompresses past the {MiB} bytes its header claims" in str(err)
    assert peak < PEAK_BOUND


def test_a_cut_chunk_that_claims_a_tebibyte_is_refused(tmp_path: Path) -> None:
    path = written(tmp_path, "cut.mcap", bombs.tiny_claim_bomb(TiB)[:-3])
    err, _ = refused(path, read_log)
    assert f"claims {TiB} bytes" in str(err)


def _indexed_log(path: Path, compression: str) -> list[int]:
    """A real indexed log of several chunks; the file offset of each chunk."""
    with LogWriter(path, chunk_size=4000, compression=compression) as w:  # type: ignore[arg-type]
        for i in range(200):
            t = T0 + i * 10_000_000
            sample = imu_sample(t, i)
            w.write_imu(t, sample.accel, sample.gyro)
            if i % 10 == 0:
                w.write_radar(t, radar_frame(t, i, n=30).points)
    with open(path, "rb") as f:
        summary = make_reader(f).get_summary()
    assert summary is not None
    return sorted(c.chunk_start_offset for c in summary.chunk_indexes)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_an_indexed_log_whose_chunk_header_is_raised_to_a_tebibyte_is_refused(
    tmp_path: Path, compression: str
) -> None:
    path = tmp_path / "indexed.mcap"
    offsets = _indexed_log(path, compression)
    assert len(offsets) > 3
    data = bytearray(path.read_bytes())
    # chunk record: opcode, length, then start time, end time, uncompressed size, ...
    struct.pack_into("<Q", data, offsets[2] + 9 + 16, TiB)
    path.write_bytes(bytes(data))
    with McapFile(path) as f:
        assert f.indexed
    err, peak = refused(path, read_log)
    assert str(err).startswith(f"{path}: chunk at offset {offsets[2]} claims {TiB} bytes")
    assert peak < PEAK_BOUND


def test_chunks_each_within_bound_stop_at_the_log_total(tmp_path: Path) -> None:
    limits = DecompressionLimits(chunk_bytes=64 * KiB, log_bytes=256 * KiB, ratio=1e9)
    inflated = 9 * 7000  # 63 KB of zeros: 7000 empty records of opcode 0, skipped as unknown
    path = written(tmp_path, "many.mcap", bombs.many_chunks(10, inflated))

    with McapFile(path, limits) as f, pytest.raises(DecompressionLimitError) as err:
        list(f.messages())

    one = (path.stat().st_size - 8 - len(bombs.header())) // 10
    fifth = 8 + len(bombs.header()) + 4 * one  # four chunks (252,000 bytes) fit in 256 KiB
    assert f"chunk at offset {fifth} would take the log past 262144 bytes" in str(err.value)
    assert "in all (after 252000;" in str(err.value)


def test_a_small_file_may_not_inflate_past_the_ratio_once_past_one_chunk(tmp_path: Path) -> None:
    limits = DecompressionLimits(chunk_bytes=64 * KiB, log_bytes=GiB, ratio=20)
    path = written(tmp_path, "ratio.mcap", bombs.many_chunks(4, 9 * 7000))
    assert max(64 * KiB, 20 * path.stat().st_size) < 4 * 9 * 7000

    with McapFile(path, limits) as f, pytest.raises(DecompressionLimitError, match="20 x"):
        list(f.messages())


def test_each_pass_over_a_file_has_its_own_budget(tmp_path: Path) -> None:
    limits = DecompressionLimits(chunk_bytes=64 * KiB, log_bytes=128 * KiB, ratio=1e9)
    path = written(tmp_path, "two.mcap", bombs.many_chunks(2, 9 * 7000))
    with McapFile(path, limits) as f:
        for _ in range(3):
            assert list(f.messages()) == []  # only empty records: nothing to yield, no error


def test_a_record_larger_than_one_chunk_is_not_read_into_memory(tmp_path: Path) -> None:
    limits = DecompressionLimits(chunk_bytes=64 * KiB)
    stored = bombs.chunk(bytes(200 * KiB), "", 200 * KiB)  # uncompressed: big in the file
    path = written(tmp_path, "big.mcap", bombs.MAGIC + bombs.header() + stored)

    with McapFile(path, limits) as f, pytest.raises(DecompressionLimitError, match="bytes long"):
        list(f.messages())


def test_a_zstd_frame_asking_for_a_huge_window_is_refused(tmp_path: Path) -> None:
    import zstandard

    params = zstandard.ZstdCompressionParameters(window_log=28, write_content_size=0)
    compressor = zstandard.ZstdCompressor(compression_params=params).compressobj()
    payload = compressor.compress(bytes(64 * KiB)) + compressor.flush()
    path = written(
        tmp_path, "window.mcap", bombs.MAGIC + bombs.header() + bombs.chunk(payload, "zstd", 9)
    )
    limits = DecompressionLimits(chunk_bytes=MiB)
    with McapFile(path, limits) as f, pytest.raises(DecompressionLimitError, match="window"):
        list(f.messages())


def test_a_malformed_lz4_chunk_is_bad_input_not_a_runtime_error(tmp_path: Path) -> None:
    garbage = b"\x04\x22\x4d\x18" + b"\xff" * 40  # lz4 frame magic, then nonsense
    path = written(
        tmp_path, "lz4.mcap", bombs.MAGIC + bombs.header() + bombs.chunk(garbage, "lz4", 100)
    )
    log = read_log(path)  # a scan: the malformed chunk ends it, as for zstd
    assert log.truncated
    assert not log.stats


def _read_all(path: Path) -> Iterator[tuple[str, int, bytes]]:
    with McapFile(path) as f:
        for m in f.messages():
            yield m.channel.topic, m.log_time, bytes(m.data)


@pytest.mark.parametrize("compression", ["zstd", "lz4", "none"])
def test_an_honest_log_reads_the_same_within_the_default_bounds(
    tmp_path: Path, compression: str
) -> None:
    path = tmp_path / "honest.mcap"
    _indexed_log(path, compression)
    with open(path, "rb") as f:
        expected = [
            (c.topic, m.log_time, bytes(m.data))
            for _, c, m in make_reader(f).iter_messages(log_time_order=False)
        ]
    assert list(_read_all(path)) == expected
    assert len(expected) == 220
