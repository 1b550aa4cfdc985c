"""
The inputs of ``quadgrasp batch``: mesh files, folders, built-in object names and list files.

``collect_inputs`` turns the INPUT arguments into one dict per distinct source (what to load,
its name in the database, its file size and modification time for the resume checks).
"""

import os
import pathlib

from quadgrasp_ros.cli_io import CliError

#: Suffixes of the files a folder INPUT contributes (mesh formats trimesh reads).
MESH_SUFFIXES = ('.glb', '.gltf', '.obj', '.off', '.ply', '.stl')


def _list_file(path):
    """Return the inputs of a list file (relative paths made relative to its folder)."""
    path = pathlib.Path(path)
    try:
        lines = path.read_text(encoding='utf-8').splitlines()
    except (OSError, UnicodeDecodeError) as error:
        raise CliError(f'cannot read list file {path}: {error}') from error
    entries = []
    for line in lines:
        line = line.strip()
        if not line or line.startswith('#'):
            continue
        candidate = pathlib.Path(line)
        if not candidate.is_absolute() and (path.parent / candidate).exists():
            candidate = path.parent / candidate
        entries.append(str(candidate) if candidate.exists() else line)
    return entries


def collect_inputs(inputs, lists=()):
    """
    Return the objects of the INPUT arguments: a list of dicts, one per distinct source.

    Each has ``spec`` (what ``cli_io.load_mesh`` reads), ``source`` (the path as found, or
    ``builtin:<name>``), ``name`` (the file stem; for stems found twice, the path relative to
    its folder INPUT without suffix), ``size`` and ``mtime_ns`` (None for built-ins).
    """
    from quadgrasp_core.presentation import shapes
    specs = list(inputs)
    for path in lists:
        specs += _list_file(path)
    found, seen = [], set()
    while specs:
        spec = specs.pop(0)
        if spec.startswith('@'):
            specs = _list_file(spec[1:]) + specs
            continue
        path = pathlib.Path(spec)
        if path.is_dir():
            files = sorted(p for p in path.rglob('*')
                           if p.is_file() and p.suffix.lower() in MESH_SUFFIXES)
            entries = [(str(p), p.relative_to(path).with_suffix('').as_posix()) for p in files]
        elif path.is_file():
            entries = [(spec, path.with_suffix('').as_posix())]
        elif spec in shapes.BUILTIN_OBJECTS:
            entries = [(spec, spec)]
        else:
            raise CliError(f'input {spec}: no such file or folder, and not a built-in object '
                           f'(built-in: {", ".join(shapes.BUILTIN_OBJECTS)})')
        for file_spec, relative in entries:
            builtin = not pathlib.Path(file_spec).is_file()
            source = f'builtin:{file_spec}' if builtin else file_spec
            if source in seen:
                continue
            seen.add(source)
            stat = None if builtin else os.stat(file_spec)
            found.append({'spec': file_spec, 'source': source,
                          'stem': file_spec if builtin else pathlib.Path(file_spec).stem,
                          'relative': relative,
                          'size': None if stat is None else int(stat.st_size),
                          'mtime_ns': None if stat is None else int(stat.st_mtime_ns)})
    stems = {}
    for item in found:
        stems[item['stem']] = stems.get(item['stem'], 0) + 1
    for item in found:
        item['name'] = item['stem'] if stems[item['stem']] == 1 else item.pop('relative')
        item.pop('relative', None)
        item.pop('stem')
    return found
