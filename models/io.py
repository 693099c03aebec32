"""Model files: ``.npz`` arrays plus a JSON header, never pickled.

A model file is a zip archive of ``.npy`` members, readable by
``numpy.load(path, allow_pickle=False)``. The writer is byte-deterministic
(fixed member order, fixed zip timestamps and attributes, fixed compression
level), so the same model always gives the same bytes. The reader checks
every member's ``.npy`` header before reading it and refuses object arrays,
so nothing is ever unpickled. It is bounded: the JSON header is read first
(size and nesting capped), every other member's shape must agree with the
header's sizes before its data is inflated, and inflating stops at the bytes
that shape needs, so a small file cannot make it allocate more than the model
it declares. See ``docs/model-format.md`` for the layout.
"""

from __future__ import annotations

import json
import lzma
import math
import re
import tokenize
import zipfile
import zlib
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from models._atomic import atomic_write_bytes
from models._format import FORMAT_NAME, FORMAT_VERSION, MEMBER_DTYPES, READ_VERSIONS, model_bytes
from models.errors import ModelError, ModelFileError
from models.grid import StateGrid
from models.transition import TransitionModel

__all__ = ["save_model", "load_model", "model_bytes", "read_model_arrays", "FORMAT_NAME", "FORMAT_VERSION",
           "MAX_HEADER_BYTES", "MAX_HEADER_DEPTH"]

_REQUIRED = ("header", "cells", "P_data", "P_indices", "P_indptr", "cost", "terminal")
_COUNTS = ("counts_data", "counts_indices", "counts_indptr")

#: Largest JSON header accepted (bytes) and deepest nesting of its objects and lists.
MAX_HEADER_BYTES = 64 << 20
MAX_HEADER_DEPTH = 64
_CHUNK = 1 << 20  # members are inflated in pieces of this size into their preallocated array
_UNREADABLE_FLAGS = 0x1 | 0x20 | 0x40  # zip flag bits: encrypted, compressed patched data, strong encryption
_COMPRESSIONS = (zipfile.ZIP_STORED, zipfile.ZIP_DEFLATED, zipfile.ZIP_BZIP2, zipfile.ZIP_LZMA)
_JSON_STRING = re.compile(r'"[^"\\]*(?:\\.[^"\\]*)*"', re.S)
_OPENERS = np.frombuffer(b"[{", dtype=np.uint8)
_CLOSERS = np.frombuffer(b"]}", dtype=np.uint8)


def save_model(model: TransitionModel, path) -> Path:
    """Write ``model`` to ``path`` atomically (temporary file, then rename).

    The bytes depend only on the model: saving the same model twice gives
    identical files.

    Returns
    -------
    pathlib.Path
        The path written (exactly ``path``; no suffix is added).
    """
    if not isinstance(model, TransitionModel):
        raise ModelError(f"save_model needs a TransitionModel, got {type(model).__name__}")
    return atomic_write_bytes(path, model_bytes(model))


def _check_json_depth(text: str, where: str) -> None:
    """Refuse a header nested deeper than ``MAX_HEADER_DEPTH`` before ``json.loads`` recurses into it."""
    if "[" not in text and "{" not in text:
        return
    bare = _JSON_STRING.sub('""', text).encode("utf-8")  # brackets inside strings do not nest
    b = np.frombuffer(bare, dtype=np.uint8)
    step = np.isin(b, _OPENERS).astype(np.int64) - np.isin(b, _CLOSERS).astype(np.int64)
    depth = int(np.cumsum(step).max()) if step.size else 0
    if depth > MAX_HEADER_DEPTH:
        raise ModelFileError(f"{where} has a JSON header nested {depth} levels deep; at most {MAX_HEADER_DEPTH} "
                             f"are accepted")


def _npy_header(fh, name: str, where: str) -> tuple[tuple[int, ...], bool, np.dtype]:
    """Shape, Fortran flag and dtype from a ``.npy`` member's header; refuses object arrays."""
    version = np.lib.format.read_magic(fh)
    if version not in ((1, 0), (2, 0)):
        raise ModelFileError(f"{where}: array {name!r} has unsupported .npy version {version}")
    try:  # numpy parses the header's dict with tokenize and ast: a damaged one raises their errors
        if version == (1, 0):
            shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
        else:
            shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
    except (ValueError, TypeError, SyntaxError, tokenize.TokenError, RecursionError, MemoryError) as exc:
        raise ModelFileError(f"{where}: array {name!r} has an unreadable .npy header ({type(exc).__name__}: "
                             f"{' '.join(str(exc).split())[:200]})") from None
    if dtype.hasobject:
        raise ModelFileError(f"{where}: array {name!r} is an object array (pickled Python objects); "
                             f"stmplan never unpickles model files")
    expected = MEMBER_DTYPES.get(name)
    if expected is not None and dtype.kind not in expected[1]:
        raise ModelFileError(f"{where}: array {name!r} has dtype {dtype}, expected {np.dtype(expected[0])}")
    return tuple(int(d) for d in shape), bool(fortran), dtype


def _read_member(zf: zipfile.ZipFile, info: zipfile.ZipInfo, where: str, check, *, max_bytes: int | None = None):
    """One ``.npy`` member, read only after its declared shape passed ``check``; never unpickles.

    ``check(name, shape, dtype)`` raises when the shape contradicts the JSON header; it returns False
    for a member the loader does not use (its header is checked, its data never read). Decompression
    stops at the size the shape needs: a member that inflates to more is refused, whatever the zip's
    own ``file_size`` field says.
    """
    name = info.filename[:-4]
    with zf.open(info) as fh:
        shape, fortran, dtype = _npy_header(fh, name, where)
        if not check(name, shape, dtype):
            return None
        count = math.prod(shape)
        nbytes = count * dtype.itemsize
        if max_bytes is not None and nbytes > max_bytes:
            raise ModelFileError(f"{where}: array {name!r} declares {nbytes} bytes; at most {max_bytes} are accepted")
        offset = fh.tell()
        if info.file_size < offset + nbytes:
            raise ModelFileError(f"{where}: array {name!r} is truncated (the zip declares {info.file_size - offset} "
                                 f"of {nbytes} bytes)")
        if info.file_size > offset + nbytes:
            raise ModelFileError(f"{where}: array {name!r} holds {info.file_size - offset} bytes, but its shape "
                                 f"{shape} of {dtype} needs {nbytes}")
        flat = np.empty(count, dtype=dtype)
        buf = flat.view(np.uint8) if nbytes else np.empty(0, np.uint8)
        pos = 0
        while pos < nbytes:
            chunk = fh.read(min(_CHUNK, nbytes - pos))
            if not chunk:
                raise ModelFileError(f"{where}: array {name!r} is truncated ({pos} of {nbytes} bytes)")
            buf[pos:pos + len(chunk)] = np.frombuffer(chunk, dtype=np.uint8)
            pos += len(chunk)
        if fh.read(1):  # one byte past the end: also makes zipfile check the CRC
            raise ModelFileError(f"{where}: array {name!r} inflates to more than the {nbytes} bytes its shape "
                                 f"{shape} of {dtype} needs")
    arr = flat.reshape(shape, order="F" if fortran else "C")
    return arr if dtype.isnative else arr.astype(dtype.newbyteorder("="))  # native byte order


def _members(zf: zipfile.ZipFile, where: str) -> dict[str, zipfile.ZipInfo]:
    infos: dict[str, zipfile.ZipInfo] = {}
    for info in zf.infolist():
        if not info.filename.endswith(".npy"):
            raise ModelFileError(f"{where} has an unexpected member {info.filename!r}")
        if info.flag_bits & _UNREADABLE_FLAGS:  # zipfile raises RuntimeError / NotImplementedError for these
            raise ModelFileError(f"{where}: member {info.filename!r} is encrypted or patched (zip flags "
                                 f"{info.flag_bits:#06x}); a model file is neither")
        if info.compress_type not in _COMPRESSIONS:
            raise ModelFileError(f"{where}: member {info.filename!r} uses zip compression method "
                                 f"{info.compress_type}; stored, deflate, bzip2 and lzma are read")
        if info.filename in infos:
            raise ModelFileError(f"{where} has the member {info.filename!r} twice")
        infos[info.filename] = info
    missing = [k for k in _REQUIRED if f"{k}.npy" not in infos]
    if missing:
        raise ModelFileError(f"{where} lacks arrays {missing}")
    return infos


def _parse_header(hdr: np.ndarray, where: str) -> dict:
    try:
        text = hdr.tobytes().decode("utf-8")
        _check_json_depth(text, where)
        header = json.loads(text)
    except (UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise ModelFileError(f"{where} has an unreadable JSON header: {exc}") from None
    except RecursionError:
        raise ModelFileError(f"{where} has a JSON header nested too deeply") from None
    if not isinstance(header, dict):
        raise ModelFileError(f"{where} has a JSON header that is a {type(header).__name__}, not an object")
    if header.get("format") != FORMAT_NAME:
        raise ModelFileError(f"{where} is not a stmplan model file (format {header.get('format')!r}, "
                             f"expected {FORMAT_NAME!r})")
    version = header.get("format_version")
    if version not in READ_VERSIONS or isinstance(version, bool):
        raise ModelFileError(f"{where} has format version {version!r}; this stmplan reads versions "
                             f"{', '.join(map(str, READ_VERSIONS))}")
    return header


def _header_check(name: str, shape: tuple[int, ...], dtype: np.dtype, where: str) -> bool:
    if len(shape) != 1 or dtype.itemsize != 1:
        raise ModelFileError(f"{where} has a header array of shape {shape} and dtype {dtype}, expected 1-D bytes")
    return True


def read_model_arrays(path) -> tuple[dict, dict[str, np.ndarray]]:
    """The parsed JSON header and the raw arrays of a model file, checked but not assembled.

    The header member is read first (at most ``MAX_HEADER_BYTES``, nested at most
    ``MAX_HEADER_DEPTH`` deep); every other member's declared shape is checked against
    the header's ``n_states``, ``n_actions``, ``nnz`` and ``counts_nnz`` before a byte
    of its data is inflated, and inflating stops at the size that shape needs.
    Members the loader does not use are checked (no object arrays) but not read.

    Raises
    ------
    ModelFileError
        Missing, unreadable, truncated or corrupt file, an object array, an
        unreadable, oversized or too deeply nested header, a wrong format name or
        an unknown format version, sizes that contradict the header.
    """
    path = Path(path)
    where = f"model file {str(path)!r}"
    if not path.exists():
        raise ModelFileError(f"{where} does not exist")
    if not path.is_file():
        raise ModelFileError(f"{where} is not a regular file")
    try:
        with zipfile.ZipFile(path, "r") as zf:
            infos = _members(zf, where)
            hdr = _read_member(zf, infos["header.npy"], where, lambda *a: _header_check(*a, where),
                               max_bytes=MAX_HEADER_BYTES)
            header = _parse_header(hdr, where)
            expect = _expected_shapes(header, {k[:-4] for k in infos}, where)
            arrays = {"header": hdr}

            def check(name: str, shape: tuple[int, ...], dtype: np.dtype) -> bool:
                if name not in expect:
                    return False
                want = expect[name]
                if want is None:  # counts of a file without counts_nnz: 1-D, at most dense
                    n, m = header["n_states"], header["n_actions"]
                    if len(shape) != 1 or shape[0] > n * m * n:
                        raise ModelFileError(f"{where}: array {name!r} has shape {shape}, expected 1-D with at most "
                                             f"{n * m * n} entries (n_states={n}, n_actions={m})")
                    return True
                if shape != want:
                    raise ModelFileError(f"{where}: array {name!r} has shape {shape}, but the header's sizes "
                                         f"(n_states={header['n_states']}, n_actions={header['n_actions']}, "
                                         f"nnz={header['nnz']}) need {want}")
                return True

            for key, info in infos.items():
                if key != "header.npy":
                    arr = _read_member(zf, info, where, check)
                    if arr is not None:
                        arrays[key[:-4]] = arr
    except ModelFileError:
        raise
    except MemoryError:
        raise ModelFileError(f"{where} needs more memory than is available for the sizes its header declares") from None
    except (zipfile.BadZipFile, zipfile.LargeZipFile, EOFError, zlib.error, ValueError, KeyError, NotImplementedError,
            lzma.LZMAError) as exc:
        raise ModelFileError(f"{where} is corrupt or truncated ({type(exc).__name__}: {exc})") from None
    except OSError as exc:
        raise ModelFileError(f"{where} cannot be read ({type(exc).__name__}: {exc})") from None
    return header, arrays


def _expected_shapes(header: dict, present: set[str], where: str) -> dict[str, tuple[int, ...]]:
    """The shape of every member the header's sizes call for (checked for consistency among themselves)."""
    def integer(key: str) -> int:
        v = header.get(key)
        if not isinstance(v, int) or isinstance(v, bool) or v < 0:
            raise ModelFileError(f"{where}: header key {key!r} is {v!r}, expected a non-negative integer")
        return v

    n, m, nnz = integer("n_states"), integer("n_actions"), integer("nnz")
    for key, typ in (("actions", list), ("coordinates", list), ("meta", dict), ("has_counts", bool)):
        if not isinstance(header.get(key), typ):
            raise ModelFileError(f"{where}: header key {key!r} is {header.get(key)!r}, expected a {typ.__name__}")
    if len(header["actions"]) != m:
        raise ModelFileError(f"{where}: header lists {len(header['actions'])} actions but n_actions is {m}")
    dense = n * m * n  # a row of P holds at most n entries
    if nnz > dense:
        raise ModelFileError(f"{where}: header key 'nnz' is {nnz}, more than the {dense} entries "
                             f"n_states={n}, n_actions={m} allow")
    expect = {"cells": (n,), "cost": (n, m), "terminal": (n,), "P_data": (nnz,), "P_indices": (nnz,),
              "P_indptr": (n * m + 1,)}
    if header["format_version"] >= 2:  # version 2: the control sets, when some action is disabled
        if not isinstance(header.get("has_enabled", False), bool):
            raise ModelFileError(f"{where}: header key 'has_enabled' is {header['has_enabled']!r}, expected a bool")
        if header.get("has_enabled", False):
            if "enabled" not in present:
                raise ModelFileError(f"{where}: the header announces control sets but array 'enabled' is missing")
            expect["enabled"] = (n, m)
    if _discount_header(header, where) == "per-row":
        if "discount" not in present:
            raise ModelFileError(f"{where}: the header announces per-row discount factors but array 'discount' "
                                 f"is missing")
        expect["discount"] = (n, m)
    if header["has_counts"]:
        missing = [k for k in _COUNTS if k not in present]
        if missing:
            raise ModelFileError(f"{where}: the header announces counts but arrays {missing} are missing")
        cnnz = integer("counts_nnz") if header.get("counts_nnz") is not None else None
        if cnnz is not None and cnnz > dense:
            raise ModelFileError(f"{where}: header key 'counts_nnz' is {cnnz}, more than the {dense} entries "
                                 f"n_states={n}, n_actions={m} allow")
        expect.update(counts_indptr=(n * m + 1,))
        if cnnz is not None:
            expect.update(counts_data=(cnnz,), counts_indices=(cnnz,))
        else:  # files without counts_nnz: bounded by the dense size
            expect.update(counts_data=None, counts_indices=None)
    return expect


def _discount_header(header: dict, where: str) -> str | None:
    """``None`` (no discount), ``"scalar"`` (header key ``discount``) or ``"per-row"`` (``has_discount``).

    Version 3 only; the factors' range is the model's check (``TransitionModel``).
    """
    keys = [k for k in ("discount", "has_discount") if k in header]
    if header["format_version"] < 3:
        if keys:
            raise ModelFileError(f"{where}: header key {keys[0]!r} needs format version 3, the file says "
                                 f"{header['format_version']}")
        return None
    if len(keys) == 2:
        raise ModelFileError(f"{where}: the header has both 'discount' and 'has_discount'; a model has one discount")
    if "has_discount" in header:
        if header["has_discount"] is not True:
            raise ModelFileError(f"{where}: header key 'has_discount' is {header['has_discount']!r}, expected true")
        return "per-row"
    if "discount" in header:
        d = header["discount"]
        if isinstance(d, bool) or not isinstance(d, (int, float)):
            raise ModelFileError(f"{where}: header key 'discount' is {d!r}, expected a number in (0, 1]")
        return "scalar"
    return None


def _csr(arrays: dict[str, np.ndarray], prefix: str, shape: tuple[int, int], where: str) -> sp.csr_matrix:
    data, indices, indptr = (arrays[f"{prefix}_{k}"] for k in ("data", "indices", "indptr"))
    if indptr[0] != 0 or indptr[-1] != data.size or np.any(np.diff(indptr) < 0):
        raise ModelFileError(f"{where}: {prefix}_indptr is not a valid row pointer for {data.size} entries")
    if indices.size and (indices.min() < 0 or indices.max() >= shape[1]):
        raise ModelFileError(f"{where}: {prefix}_indices has a column outside 0..{shape[1] - 1}")
    return sp.csr_matrix((data, indices, indptr), shape=shape)


def _check_counts_support(model: TransitionModel, where: str) -> None:
    """Refuse counts that contradict ``P``: a transition sampled at least once must have a probability > 0."""
    sampled = model.counts.copy()
    sampled.data = (sampled.data > 0).astype(np.float64)
    sampled.eliminate_zeros()
    allowed = sampled.multiply(model.P != 0).tocsr()
    if allowed.nnz == sampled.nnz:
        return
    bad = (sampled - allowed).tocoo()
    bad.eliminate_zeros()
    k = int(np.lexsort((bad.col, bad.row))[0])
    row, j = int(bad.row[k]), int(bad.col[k])
    i, u = divmod(row, model.n_actions)
    raise ModelFileError(f"{where}: counts contradict P: state {i} ({model.state_label(i)}), action "
                         f"{model.actions[u]!r} -> state {j} was sampled {float(model.counts[row, j]):g} times but "
                         f"has probability 0")


def load_model(path) -> TransitionModel:
    """Read a model written by :func:`save_model`.

    Memory use is bounded by the sizes the header declares (see :func:`read_model_arrays`).

    Raises
    ------
    ModelFileError
        Missing, unreadable, truncated or corrupt file, an unknown format or
        version, missing or inconsistent arrays, counts that contradict ``P``,
        or arrays that do not form a valid model (the message then carries the
        model's own complaint).
    """
    path = Path(path)
    where = f"model file {str(path)!r}"
    header, arrays = read_model_arrays(path)
    n, m = header["n_states"], header["n_actions"]
    try:
        grid = StateGrid.from_json(header["coordinates"])
        P = _csr(arrays, "P", (n * m, n), where)
        counts = _csr(arrays, "counts", (n * m, n), where) if header["has_counts"] else None
        discount = arrays.get("discount", header.get("discount"))
        model = TransitionModel(grid, arrays["cells"], tuple(header["actions"]), P, arrays["cost"],
                                arrays["terminal"], counts=counts, meta=header["meta"], enabled=arrays.get("enabled"),
                                discount=discount)
    except ModelFileError:
        raise
    except ModelError as exc:
        raise ModelFileError(f"{where}: {exc}") from None
    except RecursionError:
        raise ModelFileError(f"{where} has a JSON header nested too deeply") from None
    except MemoryError:
        raise ModelFileError(f"{where} needs more memory than is available for the sizes its header declares") from None
    except (KeyError, TypeError, ValueError, IndexError) as exc:
        raise ModelFileError(f"{where} is inconsistent ({type(exc).__name__}: {exc})") from None
    if model.counts is not None:
        _check_counts_support(model, where)
    return model
