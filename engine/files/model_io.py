"""Versioned model files: one ``.npz`` holding named arrays plus a JSON metadata record; never pickle."""

from __future__ import annotations

import io
import json
import zipfile
from collections.abc import Collection
from pathlib import Path

import numpy as np

from engine.files.atomic import atomic_write_bytes
from engine.constants import MODEL_FORMAT_VERSION
from engine.errors import ModelError
from engine.files.fileio import read_bytes

MODEL_FORMAT = "mien-model"
META_KEY = "__meta__"
#: Uncompressed size a model file may declare, all arrays together (the bundled ASM, the largest model, holds 8 MB;
#: one trained on a big dataset a few tens): a 960 MB zero-filled extra member is refused before it is inflated.
MAX_MODEL_BYTES = 256 << 20
#: Size of the metadata record.
MAX_META_BYTES = 16 << 20


def save_model(path: str | Path, kind: str, meta: dict, arrays: dict[str, np.ndarray]) -> None:
    """Write ``arrays`` and ``meta`` (JSON-serialisable) as a Mien model of ``kind``, atomically.

    Parameters
    ----------
    path : str or Path
        File to write.
    kind : str
        Model kind stored in the metadata (e.g. ``"pdm"``), checked by :func:`load_model`.
    meta : dict
        JSON-serialisable metadata, merged with the format record.
    arrays : dict of str to ndarray
        Named numeric arrays.

    Raises
    ------
    TypeError
        An array has dtype object.
    """
    record = {"format": MODEL_FORMAT, "format_version": MODEL_FORMAT_VERSION, "kind": kind, **meta}
    blob = np.frombuffer(json.dumps(record, sort_keys=True).encode("utf-8"), dtype=np.uint8)
    for name, arr in arrays.items():
        if np.asarray(arr).dtype == object:
            raise TypeError(f"array {name!r} has dtype object; models never store Python objects")
    buf = io.BytesIO()
    np.savez_compressed(buf, **{META_KEY: blob}, **{k: np.asarray(v) for k, v in arrays.items()})
    atomic_write_bytes(path, buf.getvalue())


def load_model(path: str | Path, kind: str, *, scheme: str | None = None, max_bytes: int = MAX_MODEL_BYTES,
               members: Collection[str] | None = None) -> tuple[dict, dict[str, np.ndarray]]:
    """Read a Mien model of ``kind`` (optionally checking its scheme); returns (meta, arrays).

    ``members``, if given, lists every array the kind may hold: any other is refused before it is inflated.

    Parameters
    ----------
    path : str or Path
        Model file.
    kind : str
        Kind the model must be.
    scheme : str, optional
        Scheme name the model must be for; None accepts any.
    max_bytes : int, default MAX_MODEL_BYTES (256 MiB)
        Most bytes the file and its uncompressed members may hold.
    members : collection of str, optional
        Every array name the kind may hold; None accepts any.

    Returns
    -------
    meta : dict
        The metadata record.
    arrays : dict of str to ndarray
        The arrays by name.

    Raises
    ------
    ModelError
        Missing, oversized, pickled, foreign or corrupt file, unknown members, or wrong format version, kind or scheme.
    """
    path = Path(path)
    data = read_bytes(path, max_bytes=max_bytes, what="model", error=ModelError)
    if data[:1] == b"\x80":  # the pickle protocol 2+ opcode PROTO starts every such pickle
        raise ModelError(f"{path}: is a Python pickle, not a Mien model; pickles are never loaded")
    if not zipfile.is_zipfile(io.BytesIO(data)):
        raise ModelError(f"{path}: not a Mien model (.npz) file")
    try:
        _check_declared_sizes(data, path, max_bytes)
        with np.load(io.BytesIO(data), allow_pickle=False) as npz:
            if META_KEY not in npz.files:
                raise ModelError(f"{path}: .npz without Mien metadata (not a Mien model)")
            blob = npz[META_KEY]
            if blob.dtype != np.uint8 or blob.ndim != 1 or blob.size > MAX_META_BYTES:
                raise ModelError(f"{path}: metadata is not a UTF-8 JSON record")
            meta = json.loads(blob.tobytes().decode("utf-8"))
            if members is not None:
                unknown = sorted(set(npz.files) - set(members) - {META_KEY})
                if unknown:  # refused before they are inflated
                    raise ModelError(f"{path}: unknown arrays {unknown[:5]} (tampered, or not written by Mien)")
            arrays = {k: npz[k] for k in npz.files if k != META_KEY}
    except ModelError:
        raise
    except (ValueError, RecursionError) as exc:  # JSON, UTF-8, numpy header errors
        if "pickle" in str(exc).lower():
            raise ModelError(f"{path}: holds pickled objects; refused") from None
        raise ModelError(f"{path}: corrupt model file ({exc})") from None
    except Exception as exc:  # noqa: BLE001 - zipfile/zlib/numpy raise many types on a damaged file; all mean corrupt
        raise ModelError(f"{path}: corrupt or truncated model file ({exc.__class__.__name__}: {exc})") from None
    if not isinstance(meta, dict) or meta.get("format") != MODEL_FORMAT:
        raise ModelError(f"{path}: not a Mien model")
    if meta.get("format_version") != MODEL_FORMAT_VERSION:
        raise ModelError(
            f"{path}: model format version {meta.get('format_version')!r}; this Mien reads version {MODEL_FORMAT_VERSION}"
        )
    if meta.get("kind") != kind:
        raise ModelError(f"{path}: is a {meta.get('kind')!r} model, expected a {kind!r} model")
    if scheme is not None and meta.get("scheme") != scheme:
        raise ModelError(f"{path}: model is for scheme {meta.get('scheme')!r}, expected {scheme!r}")
    return meta, arrays


def _check_declared_sizes(data: bytes, path, max_bytes: int) -> None:
    """Refuse a zip bomb before decompressing: members' total size, and each array's header against its member."""
    with zipfile.ZipFile(io.BytesIO(data)) as zf:
        infos = zf.infolist()
        total = sum(i.file_size for i in infos)
        if total > max_bytes:
            raise ModelError(f"{path}: declares {total} bytes uncompressed, over the limit of {max_bytes} (refused)")
        for info in infos:
            with zf.open(info) as fh:
                version = np.lib.format.read_magic(fh)
                read_header = np.lib.format.read_array_header_1_0 if version == (1, 0) else \
                    np.lib.format.read_array_header_2_0
                shape, _, dtype = read_header(fh, max_header_size=10_000)
                if dtype.hasobject:
                    raise ModelError(f"{path}: holds pickled objects; refused")
                if int(np.prod(shape, dtype=object)) * dtype.itemsize > info.file_size:
                    raise ModelError(f"{path}: array {info.filename!r} declares shape {shape}, more data than it holds")


def meta_info(meta: dict, path) -> dict:
    """The free-form ``info`` record of a model's metadata (a JSON object, or refused as tampered).

    Parameters
    ----------
    meta : dict
        A model's metadata record.
    path : str or Path
        Model file, for error messages.

    Returns
    -------
    dict
        A copy of ``meta["info"]`` (empty if absent).

    Raises
    ------
    ModelError
        ``info`` is not a JSON object.
    """
    info = meta.get("info", {})
    if not isinstance(info, dict):
        raise ModelError(f"{path}: metadata 'info' must be a JSON object, got {type(info).__name__}")
    return dict(info)


def require(arrays: dict[str, np.ndarray], path, name: str, shape: tuple | None = None) -> np.ndarray:
    """Fetch array ``name`` from a loaded model, checking it is finite and (optionally) its shape.

    Parameters
    ----------
    arrays : dict of str to ndarray
        Arrays of a loaded model.
    path : str or Path
        Model file, for error messages.
    name : str
        Array to fetch.
    shape : tuple of int or None, optional
        Expected shape, None entries matching any length; None: any shape.

    Returns
    -------
    ndarray
        The array.

    Raises
    ------
    ModelError
        Missing, not numeric, the wrong shape, or NaN/inf.
    """
    if name not in arrays:
        raise ModelError(f"{path}: model lacks array {name!r}")
    arr = arrays[name]
    if arr.dtype.kind not in "biuf":  # str, bytes, structured, datetime, complex: not a model's numbers
        raise ModelError(f"{path}: array {name!r} has dtype {arr.dtype}, expected numbers (tampered or corrupt)")
    if shape is not None and (arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape))):
        raise ModelError(f"{path}: array {name!r} has shape {arr.shape}, expected {shape}")
    if arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise ModelError(f"{path}: array {name!r} holds NaN or inf (tampered or corrupt)")
    return arr


def require_spread(points: np.ndarray, path, what: str) -> np.ndarray:
    """``points`` (n, 2) of a model if they span something (two distinct points at least), else :class:`ModelError`:
    a similarity estimated on coincident points is undefined, and the error must blame the model, not the photo.

    Parameters
    ----------
    points : ndarray, shape (n, 2)
        Points of a model.
    path : str or Path
        Model file, for error messages.
    what : str
        What the points are, for the message.

    Returns
    -------
    ndarray
        ``points`` unchanged.

    Raises
    ------
    ModelError
        Fewer than two distinct points, or non-finite ones.
    """
    pts = np.asarray(points, dtype=float).reshape(-1, 2)
    spread = float(((pts - pts.mean(axis=0)) ** 2).sum()) if len(pts) else 0.0
    if len(pts) < 2 or not np.isfinite(spread) or spread <= 1e-12 * max(1.0, float(np.abs(pts).max()) ** 2):
        raise ModelError(f"{path}: the model's {what} coincide (tampered or corrupt)")
    return points
