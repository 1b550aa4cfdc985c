"""Output files written atomically: a hidden temporary file beside the target, renamed onto it."""

import os
import pathlib
import secrets


def open_temporary(path):
    """
    Create a new hidden temporary file beside ``path``; return ``(descriptor, its path)``.

    The file gets the permissions a plain ``open(path, 'w')`` would give (0o666 less the
    umask), unlike ``tempfile.mkstemp`` (0o600), so that renaming it onto ``path`` yields an
    ordinary file.
    """
    path = pathlib.Path(path)
    while True:
        temporary = path.parent / f'.{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp'
        try:
            return os.open(temporary, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666), str(temporary)
        except FileExistsError:
            continue
