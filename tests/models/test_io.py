"""Model files: exact round trip, byte determinism, and every corrupt-file error."""

from __future__ import annotations

import json
import os
import warnings
import zipfile

import numpy as np
import pytest
import scipy.sparse as sp
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from models.errors import ModelError, ModelFileError
from models.grid import Coordinate, StateGrid
from models.io import FORMAT_NAME, FORMAT_VERSION, load_model, model_bytes, read_model_arrays, save_model
from models.maze import paper_maze
from models.transition import TransitionModel, models_equal
from tests.helpers import ROOT


def rich_model() -> TransitionModel:
    """Stochastic, partial grid (not every cell a state), units, defaults, counts and nested meta."""
    rng = np.random.default_rng(3)
    grid = StateGrid((Coordinate("x", (0.0, 0.03, 0.06), "m", default=0.03),
                      Coordinate("alpha", (-0.1745, 0.0, 0.1745), "rad", default=0.0)))
    cells = np.array([8, 0, 4, 5, 2])
    n, m = cells.size, 3
    counts = rng.integers(0, 5, size=(n * m, n)).astype(float)
    counts[np.arange(n * m), rng.integers(0, n, n * m)] += 1  # every row has a sample
    terminal = np.array([False, False, True, False, False])
    goal_rows = 2 * m + np.arange(m)
    counts[goal_rows] = 0
    counts[goal_rows, 2] = 3
    P = counts / counts.sum(axis=1, keepdims=True)
    cost = rng.uniform(0.5, 2.0, size=(n, m)).round(3)
    cost[2] = 0.0
    return TransitionModel(grid, cells, ("+x", "-x", "+alpha"), sp.csr_matrix(P), cost, terminal,
                           counts=sp.csr_matrix(counts), meta={"seed": 3, "builder": "test", "nested": {"p": [0.1, 1e-300]}})


@pytest.mark.parametrize("make", [paper_maze, rich_model])
def test_exact_round_trip(tmp_path, make):
    m = make()
    path = save_model(m, tmp_path / "m.npz")
    assert path == tmp_path / "m.npz"
    m2 = load_model(path)
    assert models_equal(m, m2)
    for a, b in ((m.P.data, m2.P.data), (m.cost, m2.cost), (m.cells, m2.cells), (m.terminal, m2.terminal)):
        assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    assert m2.grid.to_json() == m.grid.to_json()
    assert dict(m2.meta) == dict(m.meta)
    if m.counts is not None:
        assert m2.counts.data.tobytes() == m.counts.data.tobytes()
        assert np.array_equal(m2.counts.indices, m.counts.indices) and np.array_equal(m2.counts.indptr, m.counts.indptr)
    for c, c2 in zip(m.grid.coordinates, m2.grid.coordinates):
        assert (c2.name, c2.values, c2.unit, c2.default) == (c.name, c.values, c.unit, c.default)
    # The loaded model saves to the same bytes (determinism across a round trip).
    assert model_bytes(m2) == path.read_bytes()


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(n=st.integers(1, 6), m=st.integers(1, 3), seed=st.integers(0, 2**32 - 1), with_counts=st.booleans())
def test_random_models_round_trip(tmp_path, n, m, seed, with_counts):
    rng = np.random.default_rng(seed)
    counts = rng.integers(0, 3, size=(n * m, n)).astype(float)
    counts[np.arange(n * m), rng.integers(0, n, n * m)] += 1
    terminal = rng.random(n) < 0.3
    for i in np.flatnonzero(terminal):
        counts[i * m:(i + 1) * m] = 0
        counts[i * m:(i + 1) * m, i] = 1
    P = counts / counts.sum(axis=1, keepdims=True)
    cost = np.where(terminal[:, None], 0.0, rng.exponential(size=(n, m)))
    grid = StateGrid((Coordinate("a", tuple(np.sort(rng.choice(100, size=n + 2, replace=False)) / 7), "m"),))
    cells = rng.permutation(n + 2)[:n]
    model = TransitionModel(grid, cells, tuple(f"u{k}" for k in range(m)), sp.csr_matrix(P), cost, terminal,
                            counts=sp.csr_matrix(counts) if with_counts else None, meta={"seed": seed})
    path = save_model(model, tmp_path / "r.npz")
    back = load_model(path)
    assert models_equal(model, back)
    assert model_bytes(back) == path.read_bytes()


def test_same_model_same_bytes(tmp_path):
    a, b = save_model(rich_model(), tmp_path / "a.npz"), save_model(rich_model(), tmp_path / "sub" / "b.npz")
    assert a.read_bytes() == b.read_bytes()
    paper_maze().save(tmp_path / "c.npz")
    os.utime(tmp_path / "c.npz", (0, 0))
    assert (tmp_path / "c.npz").read_bytes() == model_bytes(paper_maze())
    assert a.read_bytes() != (tmp_path / "c.npz").read_bytes()
    with zipfile.ZipFile(a) as zf:
        assert {i.date_time for i in zf.infolist()} == {(1980, 1, 1, 0, 0, 0)}


def test_no_temporary_files_left_and_plain_numpy_reads_it(tmp_path):
    path = save_model(paper_maze(), tmp_path / "maze.npz")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maze.npz"]
    with np.load(path, allow_pickle=False) as z:
        header = json.loads(z["header"].tobytes().decode("utf-8"))
        # a model with every action enabled is written as version 1 (version 2 adds the control sets)
        assert header["format"] == FORMAT_NAME and header["format_version"] == 1 < FORMAT_VERSION
        P = sp.csr_matrix((z["P_data"], z["P_indices"], z["P_indptr"]), shape=(27 * 6, 27))
        assert header["actions"] == ["ur", "ul", "uf", "ub", "uu", "ud"]
        assert (P != paper_maze().P).nnz == 0


def test_file_written_by_savez_compressed_loads(tmp_path):
    header, arrays = read_model_arrays(save_model(rich_model(), tmp_path / "a.npz"))
    np.savez_compressed(tmp_path / "b.npz", **arrays)
    assert models_equal(load_model(tmp_path / "b.npz"), rich_model())


def test_foreign_but_valid_layouts_load(tmp_path):
    """Fortran order, big-endian and int32 members (e.g. written by other tools) read back to the same model."""
    header, arrays = read_model_arrays(save_model(rich_model(), tmp_path / "a.npz"))
    arrays["cost"] = np.asfortranarray(arrays["cost"])
    arrays["P_data"] = arrays["P_data"].astype(">f8")
    arrays["P_indices"] = arrays["P_indices"].astype(np.int32)
    np.savez(tmp_path / "b.npz", **arrays)
    assert models_equal(load_model(tmp_path / "b.npz"), rich_model())


def test_save_refuses_a_non_model(tmp_path):
    with pytest.raises(ModelError, match="needs a TransitionModel"):
        save_model({"P": 1}, tmp_path / "x.npz")


# ------------------------------------------------------------------------------------------ bad files
def arrays_of(model=None) -> tuple[dict, dict]:
    import io as _io

    m = model or paper_maze()
    with zipfile.ZipFile(_io.BytesIO(model_bytes(m))) as zf:
        arrays = {i.filename[:-4]: np.lib.format.read_array(zf.open(i)) for i in zf.infolist()}
    return json.loads(arrays["header"].tobytes()), arrays


def write(path, header: dict | str | None, arrays: dict) -> str:
    arrays = dict(arrays)
    if header is not None:
        text = header if isinstance(header, str) else json.dumps(header)
        arrays["header"] = np.frombuffer(text.encode(), dtype=np.uint8)
    np.savez(path, **arrays)
    return str(path)


def changed_header(**keys) -> tuple[dict, dict]:
    h, a = arrays_of()
    h.update(keys)
    return h, a


def header_and(**arrays) -> tuple[dict, dict]:
    h, a = arrays_of()
    for k, v in arrays.items():
        if v is None:
            del a[k]
        else:
            a[k] = v
    return h, a


BAD = {
    "bad header json": (lambda: ("{not json", arrays_of()[1]), "unreadable JSON header"),
    "header not an object": (lambda: ("[1, 2]", arrays_of()[1]), "is a list, not an object"),
    "header not bytes": (lambda: (None, header_and(header=np.zeros((2, 2), np.uint8))[1]), "header array of shape"),
    "wrong format name": (lambda: changed_header(format="something-else"), "not a stmplan model file"),
    "unknown version": (lambda: changed_header(format_version=4), "format version 4; this stmplan reads versions 1, 2, 3"),
    "version missing": (lambda: changed_header(format_version=None), "format version None"),
    "missing array": (lambda: header_and(cost=None), r"lacks arrays \['cost'\]"),
    "bad n_states": (lambda: changed_header(n_states="27"), "'n_states' is '27'"),
    "n_states too big": (lambda: changed_header(n_states=28), "array 'cells' has shape"),
    "nnz wrong": (lambda: changed_header(nnz=3), "array 'P_data' has shape"),
    "actions mismatch": (lambda: changed_header(actions=["a"]), "lists 1 actions but n_actions is 6"),
    "actions not a list": (lambda: changed_header(actions="abc"), "'actions' is 'abc'"),
    "meta not a dict": (lambda: changed_header(meta=[1]), "'meta' is"),
    "counts announced": (lambda: changed_header(has_counts=True), "announces counts but arrays"),
    "cost wrong shape": (lambda: header_and(cost=np.ones((27, 5))), "array 'cost' has shape"),
    "cost wrong dtype": (lambda: header_and(cost=np.ones((27, 6), dtype=np.int64)), "'cost' has dtype int64"),
    "terminal wrong dtype": (lambda: header_and(terminal=np.zeros(27, np.float64)), "'terminal' has dtype float64"),
    "indptr invalid": (lambda: header_and(P_indptr=np.r_[1, np.arange(1, 163)]), "not a valid row pointer"),
    "index out of range": (lambda: header_and(P_indices=np.full(162, 27)), "column outside 0..26"),
    "invalid model": (lambda: header_and(P_data=np.full(162, 0.5)), r"sum to 0.5, not 1"),
    "bad grid": (lambda: changed_header(coordinates=[{"name": "ix"}]), "malformed grid"),
    "grid too small": (lambda: changed_header(coordinates=[{"name": "ix", "values": [1.0]}]), "outside the grid"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_bad_contents_raise_model_file_error(tmp_path, case):
    make, match = BAD[case]
    header, arrays = make()
    path = write(tmp_path / "bad.npz", header, arrays)
    with pytest.raises(ModelFileError, match=match):
        load_model(path)


def test_missing_file_and_directory(tmp_path):
    with pytest.raises(ModelFileError, match="does not exist"):
        load_model(tmp_path / "nope.npz")
    with pytest.raises(ModelFileError, match="not a regular file"):
        load_model(tmp_path)


@pytest.mark.parametrize("mangle, match", [
    (lambda b: b"", "corrupt or truncated"),
    (lambda b: b"hello, I am not a zip file" * 10, "corrupt or truncated"),
    (lambda b: b[: len(b) // 2], "corrupt or truncated"),
    (lambda b: b[:-10], "corrupt or truncated"),
    (lambda b: b[:200] + bytes([b[200] ^ 0xFF]) + b[201:], "corrupt or truncated"),
])
def test_corrupt_and_truncated_files(tmp_path, mangle, match):
    good = model_bytes(paper_maze())
    path = tmp_path / "bad.npz"
    path.write_bytes(mangle(good))
    with pytest.raises(ModelFileError, match=match):
        load_model(path)


def _central_entry(data: bytes, member: str) -> int:
    """Offset of ``member``'s central-directory record in a zip's bytes."""
    at = data.find(b"PK\x01\x02")
    while data[at + 46:at + 46 + len(member)] != member.encode():
        at = data.find(b"PK\x01\x02", at + 1)
    return at


@pytest.mark.parametrize("field, value, match", [
    (8, 0x0001, "is encrypted or patched"),        # flag bit 0: zipfile raised RuntimeError (password required)
    (8, 0x0020, "is encrypted or patched"),        # flag bit 5: NotImplementedError (compressed patched data)
    (10, 99, "compression method 99"),             # NotImplementedError (that compression method is not supported)
])
def test_zip_features_the_reader_cannot_read_are_a_model_file_error(tmp_path, field, value, match):
    """Found by the fault campaign's mutated files: these bytes of a zip header leaked zipfile's own errors."""
    data = bytearray(model_bytes(paper_maze()))
    at = _central_entry(bytes(data), "cost.npy") + field
    data[at:at + 2] = value.to_bytes(2, "little")
    (tmp_path / "m.npz").write_bytes(bytes(data))
    with pytest.raises(ModelFileError, match=match):
        load_model(tmp_path / "m.npz")


@pytest.mark.parametrize("text", [
    "{'descr': '<f8', 'fortran_order': False, 'shape': (27, 6",     # TokenError: EOF in multi-line statement
    "{'descr': '<f8', 'fortran_order': False, 'shape': (27, 6), }\x00",
    "{'descr': '<f8', 'fortran_order': False, 'shape': (27, 6)) }",   # SyntaxError
    "{'descr': [('a', 5)], 'fortran_order': False, 'shape': (27, 6), }",  # TypeError from the dtype
])
def test_a_damaged_npy_header_is_a_model_file_error(tmp_path, text):
    """Found by a probe and the fault campaign: numpy's .npy header parser raised TokenError (tokenize)."""
    import io as _io

    members = {}
    with zipfile.ZipFile(_io.BytesIO(model_bytes(paper_maze()))) as zf:
        for info in zf.infolist():
            members[info.filename] = zf.read(info)
    blob = members["cost.npy"]
    n = int.from_bytes(blob[8:10], "little")
    head = text.encode("latin-1").ljust(n - 1, b" ") + b"\n"
    members["cost.npy"] = blob[:10] + head[:n] + blob[10 + n:]
    with zipfile.ZipFile(tmp_path / "m.npz", "w") as zf:
        for name, b in members.items():
            zf.writestr(name, b)
    with pytest.raises(ModelFileError, match="'cost' has an unreadable .npy header"):
        load_model(tmp_path / "m.npz")


def test_a_non_finite_default_is_refused_without_a_warning(tmp_path):
    header, arrays = arrays_of()
    header["coordinates"][0]["default"] = float("inf")  # JSON's Infinity, which json.loads reads
    path = write(tmp_path / "m.npz", json.dumps(header), arrays)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        with pytest.raises(ModelFileError, match="default inf of coordinate 'ix' is not one of its values"):
            load_model(path)


def test_every_byte_flip_in_data_is_caught(tmp_path):
    """A flipped byte anywhere gives a ModelFileError (CRC, zlib, header) or, rarely, the same model; never a crash."""
    good = model_bytes(paper_maze())
    path = tmp_path / "bad.npz"
    rng = np.random.default_rng(0)
    for pos in rng.choice(len(good), size=40, replace=False):
        path.write_bytes(good[:pos] + bytes([good[pos] ^ 0x55]) + good[pos + 1:])
        try:
            m = load_model(path)
        except ModelFileError:
            continue
        assert models_equal(m, paper_maze())  # e.g. a flip in an ignored zip field


class _Boom:
    """Unpickling this would create a marker file."""

    marker = ""

    def __reduce__(self):
        return (open, (self.marker, "w"))


def test_object_array_is_rejected_not_unpickled(tmp_path):
    marker = tmp_path / "UNPICKLED"
    boom = _Boom()
    boom.marker = str(marker)
    header, arrays = arrays_of()
    arrays["cells"] = np.array([boom] * 27, dtype=object)
    path = write(tmp_path / "evil.npz", header, arrays)
    with pytest.raises(ModelFileError, match="'cells' is an object array .* never unpickles"):
        load_model(path)
    assert not marker.exists()
    # Also an extra object member that the loader does not even need.
    header, arrays = arrays_of()
    arrays["extra"] = np.array([boom], dtype=object)
    with pytest.raises(ModelFileError, match="'extra' is an object array"):
        load_model(write(tmp_path / "evil2.npz", header, arrays))
    assert not marker.exists()


def test_unexpected_and_duplicate_members(tmp_path):
    path = tmp_path / "x.npz"
    save_model(paper_maze(), path)
    with zipfile.ZipFile(path, "a") as zf:
        zf.writestr("readme.txt", "hi")
    with pytest.raises(ModelFileError, match="unexpected member 'readme.txt'"):
        load_model(path)
    save_model(paper_maze(), path)
    with pytest.warns(UserWarning), zipfile.ZipFile(path, "a") as zf:
        zf.writestr("cost.npy", b"duplicate")
    with pytest.raises(ModelFileError, match="'cost.npy' twice"):
        load_model(path)


def test_truncated_member_data(tmp_path):
    header, arrays = arrays_of()
    path = tmp_path / "t.npz"
    write(path, header, arrays)
    raw = np.lib.format
    import io as _io

    buf = _io.BytesIO()
    raw.write_array(buf, np.ones((27, 6)))
    short = buf.getvalue()[:-8]
    with zipfile.ZipFile(path, "w") as zf:
        for k, v in arrays.items():
            b = _io.BytesIO()
            raw.write_array(b, v)
            zf.writestr(f"{k}.npy", short if k == "cost" else b.getvalue())
    with pytest.raises(ModelFileError, match="'cost' is truncated"):
        load_model(path)


def test_model_file_error_is_a_model_error():
    assert issubclass(ModelFileError, ModelError) and issubclass(ModelFileError, ValueError)


def test_the_documented_plain_numpy_example_runs(tmp_path, monkeypatch):
    import re

    doc = (ROOT / "docs" / "model-format.md").read_text()
    code = re.findall(r"```python\n(.*?)```", doc, re.S)[0]
    save_model(paper_maze(), tmp_path / "maze.npz")
    monkeypatch.chdir(tmp_path)
    scope: dict = {}
    exec(compile(code, "model-format.md", "exec"), scope)  # noqa: S102 - our own documentation
    m = paper_maze()
    assert np.array_equal(scope["index"], m.state_index)
    assert np.array_equal(scope["p_from_state_0"], m.transitions("ur")[0].toarray().ravel())


# ------------------------------------------------------------------------------------------ bounded loading
_ZEROS = bytes(1 << 24)  # 16 MiB, inflated 120 times: a 2e9-byte member
_INFLATED = 120 * len(_ZEROS)


class _RepeatingDeflate:
    """A deflate compressor that remembers the output for ``_ZEROS`` (full flush: position independent).

    Compressing 2e9 zero bytes takes seconds; after a full flush the compressed form of the same
    input is the same bytes wherever it falls, so it is computed once. The stream stays valid.
    """

    def __init__(self, level: int = 9) -> None:
        import zlib

        self._zlib = zlib
        self._co = zlib.compressobj(level, zlib.DEFLATED, -15)
        self._zeros: bytes | None = None

    def compress(self, data) -> bytes:
        if isinstance(data, bytes) and data is _ZEROS and self._zeros is not None:
            return self._zeros
        out = self._co.compress(data) + self._co.flush(self._zlib.Z_FULL_FLUSH)
        if isinstance(data, bytes) and data is _ZEROS:
            self._zeros = out
        return out

    def flush(self) -> bytes:
        return self._co.flush()


def _bomb(path, monkeypatch, member: str, npy_shape: tuple, dtype: str, inflated: int) -> int:
    """The maze's file with ``member`` replaced by a .npy header of ``npy_shape`` followed by zeros (streamed)."""
    import io as _io

    _, arrays = arrays_of()
    monkeypatch.setattr(zipfile, "_get_compressor", lambda *a, **k: _RepeatingDeflate())
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in arrays.items():
            if name != member:
                zf.writestr(f"{name}.npy", _npy(arr))
                continue
            head = _io.BytesIO()
            np.lib.format.write_array_header_1_0(head, {"descr": dtype, "fortran_order": False, "shape": npy_shape})
            with zf.open(f"{name}.npy", "w") as fh:
                fh.write(head.getvalue())
                for _ in range(-(-inflated // len(_ZEROS))):
                    fh.write(_ZEROS)
    monkeypatch.undo()
    return path.stat().st_size


def _npy(arr) -> bytes:
    import io as _io

    b = _io.BytesIO()
    np.lib.format.write_array(b, arr)
    return b.getvalue()


def _load_bounded(path, match: str, max_mib: float = 32, max_seconds: float = 5.0) -> None:
    """load_model raises ModelFileError(match) quickly and with a small peak allocation."""
    import time
    import tracemalloc

    tracemalloc.start()
    t = time.perf_counter()
    try:
        with pytest.raises(ModelFileError, match=match) as err:
            load_model(path)
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert str(path) in str(err.value)
    assert peak < max_mib * 2**20, f"peak allocation {peak / 2**20:.0f} MiB"
    assert time.perf_counter() - t < max_seconds


@pytest.mark.parametrize("member, npy_shape, dtype, match", [
    # the .npy header announces what it inflates to (2e9 bytes), the JSON header says 27 x 6
    ("cost", (_INFLATED // 8,), "<f8", rf"'cost' has shape \({_INFLATED // 8},\), but the header's sizes"),
    ("header", (_INFLATED,), "|u1", f"declares {_INFLATED} bytes; at most"),
    # the .npy header says 27 x 6 (as the JSON header), the member inflates to 2e9 bytes all the same
    ("cost", (27, 6), "<f8", rf"'cost' holds {_INFLATED} bytes, but its shape \(27, 6\)"),
])
def test_deflate_bomb_is_refused_before_inflating(tmp_path, monkeypatch, member, npy_shape, dtype, match):
    path = tmp_path / "bomb.npz"
    size = _bomb(path, monkeypatch, member, npy_shape, dtype, _INFLATED)
    assert size < 3_000_000  # a ~2 MB file
    with zipfile.ZipFile(path) as zf:
        assert zf.getinfo(f"{member}.npy").file_size > 2_000_000_000
    _load_bounded(path, match)


def test_member_that_inflates_past_its_declared_size(tmp_path):
    """The zip's own size field lies (says 27 x 6 floats): inflation stops there, the CRC then fails."""
    h, a = arrays_of()
    path = tmp_path / "long.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        for name, arr in a.items():
            data = _npy(arr)
            zf.writestr(f"{name}.npy", data + (bytes(1 << 20) if name == "cost" else b""))
    # rewrite the declared uncompressed size of cost.npy (local header and central directory) to the honest one
    raw = bytearray(path.read_bytes())
    with zipfile.ZipFile(path) as zf:
        info = zf.getinfo("cost.npy")
    honest = len(_npy(a["cost"])).to_bytes(4, "little")
    lie = info.file_size.to_bytes(4, "little")
    assert raw.count(lie) >= 2
    raw = raw.replace(lie, honest)
    path.write_bytes(bytes(raw))
    _load_bounded(path, r"corrupt or truncated \(BadZipFile: Bad CRC-32 for file 'cost.npy'\)")


def test_deep_header_is_a_model_file_error(tmp_path):
    h, a = arrays_of()
    text = json.dumps(h)[:-1] + ', "deep": ' + "[" * 100_000 + "]" * 100_000 + "}"
    path = write(tmp_path / "deep.npz", text, a)
    with pytest.raises(ModelFileError, match=r"nested 100001 levels deep; at most 64") as err:
        load_model(path)
    assert str(path) in str(err.value)
    # brackets inside strings do not count, and a header at the limit loads
    h, a = arrays_of()
    h["meta"] = {"note": "[" * 1000 + '\\"{' * 100, "nest": json.loads("[" * 60 + "]" * 60)}
    assert load_model(write(tmp_path / "ok.npz", json.dumps(h), a)).meta["note"].startswith("[[[")


def test_header_sizes_that_contradict_each_other(tmp_path):
    h, a = changed_header(nnz=27 * 6 * 27 + 1)
    with pytest.raises(ModelFileError, match="'nnz' is 4375, more than the 4374 entries"):
        load_model(write(tmp_path / "a.npz", h, a))
    m = rich_model()
    h, a = arrays_of(m)
    h["counts_nnz"] = 5 * 3 * 5 + 1
    with pytest.raises(ModelFileError, match="'counts_nnz' is 76, more than the 75 entries"):
        load_model(write(tmp_path / "b.npz", h, a))


def test_counts_that_contradict_P_are_refused(tmp_path):
    m = rich_model()
    counts = m.counts.toarray()
    P = m.P.toarray()
    # state 0, action 0: a successor with samples gets probability 0 in P (the row still sums to 1)
    j = int(np.flatnonzero(counts[0] > 0)[0])
    k = int(np.flatnonzero(P[0] > 0)[-1]) if int(np.flatnonzero(P[0] > 0)[-1]) != j else int(np.flatnonzero(P[0] > 0)[0])
    P[0, k] += P[0, j]
    P[0, j] = 0.0
    bad = m.replace(P=sp.csr_matrix(P))
    path = save_model(bad, tmp_path / "c.npz")
    with pytest.raises(ModelFileError, match=rf"counts contradict P: state 0 .*action '\+x' -> state {j} was sampled"):
        load_model(path)
    # counts whose rows have no samples where P has mass are fine (smoothing): the rich model loads
    assert models_equal(load_model(save_model(m, tmp_path / "ok.npz")), m)


def test_counts_without_counts_nnz_still_load(tmp_path):
    h, a = arrays_of(rich_model())
    del h["counts_nnz"]
    assert models_equal(load_model(write(tmp_path / "a.npz", h, a)), rich_model())


def test_unused_members_are_checked_but_not_read(tmp_path):
    h, a = arrays_of()
    a["extra"] = np.zeros(10)
    assert models_equal(load_model(write(tmp_path / "a.npz", h, a)), paper_maze())
    _, arrays = read_model_arrays(tmp_path / "a.npz")
    assert "extra" not in arrays


def test_io_and_transition_do_not_import_each_other():
    """models.transition writes files through models._format; only the reader (models.io) imports the model type."""
    import grimp

    graph = grimp.build_graph("models")
    assert graph.find_shortest_chain(importer="models.transition", imported="models.io") is None
    assert graph.find_shortest_chain(importer="models._format", imported="models.transition") is None
    assert graph.find_shortest_chain(importer="models.io", imported="models.transition") is not None


def test_huge_sizes_agreed_by_header_and_member_are_refused_before_allocating(tmp_path):
    """The JSON header and cells.npy agree on 1e9 states, but the zip holds a few bytes: refused, nothing allocated."""
    import io as _io

    h, a = changed_header(n_states=10**9)
    path = tmp_path / "huge.npz"
    with zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED) as zf:
        zf.writestr("header.npy", _npy(np.frombuffer(json.dumps(h).encode(), np.uint8)))
        head = _io.BytesIO()
        np.lib.format.write_array_header_1_0(head, {"descr": "<i8", "fortran_order": False, "shape": (10**9,)})
        zf.writestr("cells.npy", head.getvalue() + bytes(64))
        for name, arr in a.items():
            if name not in ("header", "cells"):
                zf.writestr(f"{name}.npy", _npy(arr))
    _load_bounded(path, r"'cells' is truncated \(the zip declares 64 of 8000000000 bytes\)", max_mib=8)
