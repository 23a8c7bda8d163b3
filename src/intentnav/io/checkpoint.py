"""Checkpoint files: data, never code.

A checkpoint is a header and a payload::

    intentnav-checkpoint 2\\n<64 hex digits: SHA-256 of the payload>\\n<payload>

The payload is a ``torch.save`` archive of plain data only: dicts, lists, tuples, strings,
numbers, booleans, None and tensors (model weights, optimiser state, random-stream states).
Reading checks, in order and before anything is interpreted: the size, the header, the digest
over the payload's bytes, the archive's directory (stored entries only, sizes within the
file: no zip bomb), then unpickles with ``torch.load(weights_only=True)``, which builds only
those types and never calls code a file names. Older checkpoints (a bare ``torch.save``
archive) are refused with one line naming ``intentnav checkpoint upgrade``.
"""

from __future__ import annotations

import hashlib
import io
import warnings
import zipfile
from pathlib import Path
from typing import Any

from intentnav.errors import CheckpointError
from intentnav.io.files import rewrite_in_place, write_bytes

MAGIC = b"intentnav-checkpoint 2\n"
MAX_BYTES = 4 << 30  # 4 GB: far above any model here, below what would exhaust memory
MAX_ENTRIES = 100_000
MAX_DEPTH = 32
WEIGHT_BOUND = 1e6  # a trained weight this large means a broken or forged file


def checkpoint_bytes(obj: dict[str, Any], where: str) -> bytes:
    """The bytes of a checkpoint holding ``obj`` (plain data and tensors)."""
    import torch

    check_plain(obj, where)
    buf = io.BytesIO()
    torch.save(obj, buf)
    payload = buf.getvalue()
    return MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload


def save_checkpoint(obj: dict[str, Any], path: str | Path) -> Path:
    """Write ``obj`` (plain data and tensors) as a checkpoint at ``path``, atomically."""
    return write_bytes(checkpoint_bytes(obj, str(path)), path)


def _read_bytes(path: Path, what: str) -> bytes:
    if not path.is_file():
        raise CheckpointError(f"{path}: no such {what}")
    size = path.stat().st_size
    if size > MAX_BYTES:
        raise CheckpointError(f"{path}: {size / 1e9:.1f} GB, larger than any {what} intentnav writes")
    try:
        return path.read_bytes()
    except OSError as exc:
        raise CheckpointError(f"{path}: cannot read it ({exc.strerror or exc})") from exc


def is_legacy(data: bytes) -> bool:
    """A bare ``torch.save`` file (zip archive or old pickle): an intentnav checkpoint before
    version 2."""
    return data[:4] == b"PK\x03\x04" or data[:1] == b"\x80"


def load_checkpoint_file(path: str | Path, what: str = "checkpoint") -> dict[str, Any]:
    """The plain content of the checkpoint at ``path``; CheckpointError (one line) for anything
    that is not an intact checkpoint of plain data."""
    path = Path(path)
    data = _read_bytes(path, what)
    if not data.startswith(MAGIC):
        if is_legacy(data):
            raise CheckpointError(
                f"{path}: a {what} in intentnav's older format, which could run code when read; "
                f"convert it with `intentnav checkpoint upgrade {path}`"
            )
        raise CheckpointError(f"{path}: not an intentnav {what}")
    head = len(MAGIC)
    digest, payload = data[head : head + 64], data[head + 65 :]
    if data[head + 64 : head + 65] != b"\n" or hashlib.sha256(payload).hexdigest().encode() != digest:
        raise CheckpointError(f"{path}: a corrupt {what} (its bytes do not match the digest in its header)")
    return _unpickle(payload, path, what)


def _unpickle(payload: bytes, path: Path, what: str) -> dict[str, Any]:
    import torch

    check_archive(payload, path, what)
    try:
        with warnings.catch_warnings():  # torch warns on odd pickle protocols: the error says enough
            warnings.simplefilter("ignore")
            obj = torch.load(io.BytesIO(payload), map_location="cpu", weights_only=True)
    except Exception as exc:  # noqa: BLE001 - any failure here means an unusable file
        raise CheckpointError(f"{path}: not a readable {what} ({exc.__class__.__name__})") from exc
    if not isinstance(obj, dict):
        raise CheckpointError(f"{path}: not an intentnav {what} (holds a {type(obj).__name__})")
    check_plain(obj, str(path))
    return obj


def check_archive(payload: bytes, path: Path, what: str) -> None:
    """Refuse a payload whose archive could expand beyond the file (compressed entries, sizes
    past its end, too many entries) before torch reads it."""
    try:
        with zipfile.ZipFile(io.BytesIO(payload)) as z:
            infos = z.infolist()
    except Exception as exc:  # noqa: BLE001 - zipfile raises many kinds on a forged directory
        raise CheckpointError(f"{path}: not a readable {what} ({exc.__class__.__name__})") from exc
    if len(infos) > MAX_ENTRIES:
        raise CheckpointError(f"{path}: not a readable {what} ({len(infos)} archive entries)")
    total = 0
    for info in infos:
        if info.compress_type != zipfile.ZIP_STORED or info.file_size != info.compress_size:
            raise CheckpointError(f"{path}: not a readable {what} (compressed archive entry {info.filename[:60]!r})")
        total += info.file_size
    if total > len(payload):
        raise CheckpointError(f"{path}: not a readable {what} (archive sizes exceed the file)")


def check_plain(obj: Any, where: str, depth: int = 0) -> None:
    """Refuse (CheckpointError) anything but plain data and tensors, nested at most
    ``MAX_DEPTH`` deep."""
    import torch

    if depth > MAX_DEPTH:
        raise CheckpointError(f"{where}: nested deeper than {MAX_DEPTH} levels")
    if isinstance(obj, dict):
        for k, v in obj.items():
            if not isinstance(k, str | int):
                raise CheckpointError(f"{where}: a key of type {type(k).__name__}, not plain data")
            check_plain(v, where, depth + 1)
    elif isinstance(obj, list | tuple):
        for v in obj:
            check_plain(v, where, depth + 1)
    elif not isinstance(obj, str | int | float | bool | torch.Tensor | torch.Size | type(None)):
        raise CheckpointError(f"{where}: holds a {type(obj).__name__}, not plain data")


def check_weights(state: dict[str, Any], where: str, bound: float = WEIGHT_BOUND) -> None:
    """Refuse weights that are non-finite or absurdly large (|w| > ``bound``)."""
    import torch

    for name, t in state.items():
        if not isinstance(t, torch.Tensor):
            raise CheckpointError(f"{where}: weight {name!r} is a {type(t).__name__}, not a tensor")
        if t.is_floating_point() and t.numel():
            tf = t.detach().float()
            if not bool(torch.isfinite(tf).all()):
                raise CheckpointError(f"{where}: weight {name!r} holds non-finite values; refusing it")
            peak = float(tf.abs().max())
            if peak > bound:
                raise CheckpointError(f"{where}: weight {name!r} reaches {peak:.3g}, beyond any trained model's")


def legacy_digest(obj: Any) -> str:
    """SHA-256 of an older checkpoint's content (tensors by value, in key order), as version 1
    stored it inside the file (its ``sha256`` entry)."""
    import torch

    h = hashlib.sha256()

    def feed(x: Any) -> None:
        if isinstance(x, torch.Tensor):
            h.update(f"T{x.dtype}{tuple(x.shape)}".encode())
            if x.numel():
                h.update(x.detach().cpu().reshape(-1).contiguous().view(torch.uint8).numpy().tobytes())
        elif isinstance(x, dict):
            h.update(b"{")
            for k in sorted(x, key=repr):
                h.update(repr(k).encode())
                feed(x[k])
            h.update(b"}")
        elif isinstance(x, list | tuple):
            h.update(b"[")
            for v in x:
                feed(v)
            h.update(b"]")
        else:
            h.update(repr(x).encode())

    feed(obj)
    return h.hexdigest()


def upgrade_checkpoint(src: str | Path, dest: str | Path | None = None) -> dict[str, Any]:
    """Convert an older checkpoint (or segmenter weights) to version 2, reading it with
    ``weights_only`` (a file that needs more is refused, never unpickled in full). A motion
    checkpoint's own content digest must match. Writes ``dest`` (default: ``src`` itself);
    returns {"kind", "digest": "verified" | "none"}."""
    src = Path(src)
    data = _read_bytes(src, "checkpoint")
    if data.startswith(MAGIC):
        raise CheckpointError(f"{src}: already in the current format")
    if not is_legacy(data):
        raise CheckpointError(f"{src}: not an intentnav checkpoint")
    obj = _unpickle(data, src, "older checkpoint") if data[:4] == b"PK\x03\x04" else None
    if obj is None:
        raise CheckpointError(f"{src}: a pre-zip torch file; intentnav never wrote those")
    stored = obj.pop("sha256", None)
    if "version" in obj:  # a motion model's checkpoint (version 1)
        if stored is None:
            raise CheckpointError(f"{src}: has no content digest, so it cannot be verified; refusing to convert it")
        if stored != legacy_digest(obj):
            raise CheckpointError(f"{src}: corrupt (its content does not match the digest stored in it)")
        kind = str(obj.get("kind", "gan"))
    elif "format" in obj and "state" in obj:
        kind = "segmenter"
    elif "train_config" in obj and "model" in obj:
        kind = "segmenter training state"
    else:
        raise CheckpointError(f"{src}: not an intentnav checkpoint (unknown content)")
    if dest is None or Path(dest).resolve() == src.resolve():
        rewrite_in_place(checkpoint_bytes(obj, str(src)), src)  # the file the user asked to convert
    else:
        save_checkpoint(obj, dest)
    return {"kind": kind, "digest": "verified" if stored is not None else "none"}
