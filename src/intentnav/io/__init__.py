"""Everything intentnav writes or reads back as its own: atomic writes (``files``), ownership
by manifest (``owned``) and checkpoint files that are data, never code (``checkpoint``)."""

from intentnav.io.files import (
    atomic_path,
    copy_file,
    replace_block,
    require_free,
    require_output_file,
    require_writable,
    write_bytes,
    write_json,
    write_text,
)
from intentnav.io.locks import release_locks, start_command
from intentnav.io.manifest import MARKER, file_digest
from intentnav.io.owned import (
    adopt,
    claim_folder,
    commit,
    discard,
    foreign_files,
    is_ours,
    is_owned,
    record,
    refuse_inputs_inside,
    remove_file,
    remove_owned,
    temporary_for,
)

__all__ = [
    "MARKER",
    "adopt",
    "atomic_path",
    "claim_folder",
    "commit",
    "copy_file",
    "discard",
    "file_digest",
    "foreign_files",
    "is_ours",
    "is_owned",
    "record",
    "refuse_inputs_inside",
    "release_locks",
    "remove_file",
    "remove_owned",
    "replace_block",
    "require_free",
    "require_output_file",
    "require_writable",
    "start_command",
    "temporary_for",
    "write_bytes",
    "write_json",
    "write_text",
]
