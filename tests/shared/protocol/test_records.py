"""Protocol records: JSON round trips, chunk arithmetic, bad fields refused."""

from __future__ import annotations

import pytest

from shared.protocol import (
    ChunkAck,
    ChunkHeader,
    CommitReply,
    CommitRequest,
    ProtocolInputError,
    StatusReply,
    UploadRef,
    expand,
    expected_chunk_size,
    ranges,
)

REF = UploadRef("ab" * 32, 10, 4)


def test_chunk_sizes_are_full_but_the_last() -> None:
    assert REF.n_chunks == 3
    assert [expected_chunk_size(10, 4, i) for i in range(3)] == [4, 4, 2]
    assert UploadRef("ab" * 32, 8, 4).n_chunks == 2
    with pytest.raises(ProtocolInputError, match="outside"):
        expected_chunk_size(10, 4, 3)


def test_ranges_and_expand_are_inverse() -> None:
    assert ranges([5, 0, 2, 1, 1]) == [[0, 3], [5, 6]]
    assert expand(ranges([5, 0, 2, 1])) == {0, 1, 2, 5}
    assert ranges([]) == []


def test_records_round_trip_through_json() -> None:
    header = ChunkHeader(REF, "cd" * 32)
    assert ChunkHeader.from_fields(header.to_fields()) == header
    commit = CommitRequest(REF, 3, {"car": "a"})
    assert CommitRequest.from_json(commit.to_json()) == commit
    ack = ChunkAck(2, stored=False)
    assert ChunkAck.from_json(ack.to_json()) == ack
    status = StatusReply("partial", 3, ((0, 2),))
    assert StatusReply.from_json(status.to_json()) == status
    assert status.missing() == [2]
    assert StatusReply("committed", 3, (), "logs/a/b.mcap").missing() == []
    reply = CommitReply("quarantined", "quarantine/a/b.mcap", ("not_mcap",), duplicate=True)
    assert CommitReply.from_json(reply.to_json()) == reply


@pytest.mark.parametrize(
    "doc",
    [
        {"log_sha256": "xyz", "log_size": 10, "chunk_size": 4},
        {"log_sha256": "ab" * 32, "log_size": 0, "chunk_size": 4},
        {"log_sha256": "ab" * 32, "log_size": 10, "chunk_size": True},
        {"log_sha256": "ab" * 32, "log_size": "10", "chunk_size": 4},
    ],
)
def test_bad_upload_fields_are_refused(doc: dict[str, object]) -> None:
    with pytest.raises(ProtocolInputError):
        UploadRef.from_fields(doc)


def test_a_commit_with_a_wrong_chunk_count_or_version_is_refused() -> None:
    good = CommitRequest(REF, 3).to_json()
    with pytest.raises(ProtocolInputError, match="n_chunks"):
        CommitRequest.from_json(good | {"n_chunks": 4})
    with pytest.raises(ProtocolInputError, match="version"):
        CommitRequest.from_json(good | {"v": 2})
    with pytest.raises(ProtocolInputError, match="metadata"):
        CommitRequest.from_json(good | {"metadata": {"a": 1}})


@pytest.mark.parametrize(
    "fields",
    [
        {"log_size": 10**400},
        {"log_size": -1},
        {"log_size": 2**40 + 1},
        {"chunk_size": 0},
        {"chunk_size": 2**30 + 1},
        {"log_size": 2**21, "chunk_size": 1},
    ],
    ids=["log 10**400", "log -1", "log 1TiB+1", "chunk 0", "chunk 1GiB+1", "2^21 chunks"],
)
def test_sizes_out_of_the_protocols_range_are_refused_without_overflow(
    fields: dict[str, int],
) -> None:
    with pytest.raises(ProtocolInputError, match=r"log_size|chunk_size"):
        UploadRef.from_fields(REF.to_fields() | fields)
    with pytest.raises(ProtocolInputError):
        CommitRequest.from_json(CommitRequest(REF, 3).to_json() | fields)


def test_chunk_counts_are_exact_integers_at_any_size() -> None:
    assert UploadRef("ab" * 32, 2**40, 1).n_chunks == 2**40
    assert UploadRef("ab" * 32, 10**400, 3).n_chunks == -(-(10**400) // 3)
    assert UploadRef.from_fields(REF.to_fields() | {"log_size": 2**20, "chunk_size": 1}).n_chunks


@pytest.mark.parametrize(
    "doc",
    [
        {"state": "partial", "n_chunks": 2**21, "have": []},
        {"state": "partial", "n_chunks": 3, "have": [[0, 10**12]]},
        {"state": "partial", "n_chunks": 3, "have": [[-5, 1]]},
        {"state": "partial", "n_chunks": 3, "have": [[2, 3], [0, 1]]},
        {"state": "partial", "n_chunks": 3, "have": [[0, 2], [1, 3]]},
        {"state": "partial", "n_chunks": 3, "have": [[1, 1]]},
        {"state": "partial", "n_chunks": 3, "have": [[True, 2]]},
        {"state": "partial", "n_chunks": 3, "reasons": "x"},
        {"state": "committed", "n_chunks": 3, "object_key": 5},
    ],
)
def test_a_status_reply_with_out_of_range_or_malformed_fields_is_refused(
    doc: dict[str, object],
) -> None:
    with pytest.raises(ProtocolInputError):
        StatusReply.from_json(doc)


@pytest.mark.parametrize("index", [-1, 2**20, 10**400], ids=["-1", "2^20", "10^400"])
def test_a_chunk_ack_with_an_out_of_range_index_is_refused(index: int) -> None:
    with pytest.raises(ProtocolInputError, match="index"):
        ChunkAck.from_json({"ok": True, "index": index, "stored": True})
