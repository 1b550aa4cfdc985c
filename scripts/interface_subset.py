#!/usr/bin/env python3
"""
Write the part of upstream interface packages that a list of types needs, as packages to build.

The types to keep (``scripts/moveit_interfaces.types``: ``package/msg|srv|action/Name`` lines)
and every type their ``.msg``, ``.srv`` and ``.action`` files refer to, transitively, make the
closure; references into packages that are not among the given ones (``std_msgs``,
``geometry_msgs``, ...: the installed wheels) end the walk and become dependencies. For each given
package with a type in the closure, ``OUT/<package>/`` receives the upstream ``package.xml`` and
interface files of the closure, byte for byte, and a ``CMakeLists.txt`` that runs
``rosidl_generate_interfaces`` on them alone. The package and type names are the upstream ones,
and a type's RIHS01 hash depends only on its description and those of the types it refers to, so
the types built have the hashes of the full packages (docs/setup.md). Standard library only.

    interface_subset.py --list SOURCES PACKAGE...      # print the closure, one type a line
    interface_subset.py SOURCES OUT PACKAGE...         # write the packages, print their names
"""

import argparse
import pathlib
import re
import shutil
import sys

TYPES = pathlib.Path(__file__).resolve().with_name('moveit_interfaces.types')
PRIMITIVES = frozenset((
    'bool', 'byte', 'char', 'float32', 'float64', 'int8', 'uint8', 'int16', 'uint16', 'int32',
    'uint32', 'int64', 'uint64', 'string', 'wstring'))
# A field's type: an optional package, the name, then an optional string bound and array suffix.
FIELD_TYPE = re.compile(r'^(?:([A-Za-z][\w]*)/)?([A-Za-z][\w]*)(?:<=\d+)?(?:\[[^\]]*\])?$')
KINDS = {'msg': '.msg', 'srv': '.srv', 'action': '.action'}


class SubsetError(Exception):
    """A type is missing, malformed or outside the given packages' files."""


def read_types(path=TYPES):
    """Return the ``package/kind/Name`` lines of a types file, comments left out."""
    names = []
    for number, line in enumerate(pathlib.Path(path).read_text().splitlines(), 1):
        name = line.split('#', 1)[0].strip()
        if name:
            if len(name.split('/')) != 3 or name.split('/')[1] not in KINDS:
                raise SubsetError(f'{path}:{number}: expected package/msg|srv|action/Name, '
                                  f'got {name!r}')
            names.append(name)
    return names


def interface_file(sources, name):
    """Return the file of a ``package/kind/Name`` type under the sources folder."""
    package, kind, short = name.split('/')
    path = pathlib.Path(sources) / package / kind / f'{short}{KINDS[kind]}'
    if not path.is_file():
        raise SubsetError(f'{name}: no {path}')
    return path


def referenced_types(path, package):
    """
    Return the ``package/Name`` message types the fields of one interface file refer to.

    Parameters
    ----------
    path : pathlib.Path
        A ``.msg``, ``.srv`` or ``.action`` file.
    package : str
        Its package: a type named without one is of the same package.

    Returns
    -------
    set of tuple of str
        ``(package, Name)`` pairs, primitive types left out.

    """
    found = set()
    for number, line in enumerate(path.read_text().splitlines(), 1):
        text = line.strip()
        if not text or text.startswith('#') or text == '---':
            continue
        field_type = text.split()[0]
        match = FIELD_TYPE.match(field_type)
        if match is None:
            raise SubsetError(f'{path}:{number}: cannot read the type {field_type!r}')
        other, short = match.groups()
        if other is None and short in PRIMITIVES:
            continue
        found.add((other or package, short))
    return found


def closure(sources, roots, packages):
    """
    Return the types the roots need, transitively, within the given packages.

    Parameters
    ----------
    sources : pathlib.Path
        Folder with one folder per package (``<package>/msg/*.msg`` ...).
    roots : sequence of str
        ``package/kind/Name`` types to keep.
    packages : sequence of str
        The packages built from the sources; references to others end the walk.

    Returns
    -------
    dict
        ``{package: set of kind/Name}`` of the given packages, and under ``'dependencies'``
        ``{package: set of other packages its kept files refer to}``.

    """
    kept = {package: set() for package in packages}
    depends = {package: set() for package in packages}
    pending = list(roots)
    while pending:
        name = pending.pop()
        package, kind, short = name.split('/')
        if package not in kept:
            raise SubsetError(f'{name}: {package} is not one of {", ".join(packages)}')
        if f'{kind}/{short}' in kept[package]:
            continue
        kept[package].add(f'{kind}/{short}')
        for other, other_short in referenced_types(interface_file(sources, name), package):
            if other != package:
                depends[package].add(other)
            if other in kept:
                pending.append(f'{other}/msg/{other_short}')
    return {'types': kept, 'dependencies': depends}


def cmake_lists(package, files, dependencies):
    """Return a CMakeLists.txt that generates the given interface files of a package."""
    finds = ''.join(f'find_package({name} REQUIRED)\n' for name in sorted(dependencies))
    listed = ''.join(f'  "{name}"\n' for name in files)
    depends = f'  DEPENDENCIES {" ".join(sorted(dependencies))}\n' if dependencies else ''
    return (
        '# Written by scripts/interface_subset.py: the types of this package that quadgrasp\n'
        '# uses and the types they refer to (scripts/moveit_interfaces.types).\n'
        'cmake_minimum_required(VERSION 3.10)\n'
        f'project({package})\n'
        'find_package(ament_cmake REQUIRED)\n'
        'find_package(rosidl_default_generators REQUIRED)\n'
        f'{finds}'
        'rosidl_generate_interfaces(${PROJECT_NAME}\n'
        f'{listed}{depends})\n'
        'ament_export_dependencies(rosidl_default_runtime)\n'
        'ament_package()\n')


def write_subset(sources, out, roots, packages):
    """Write the subset packages into ``out``; return their names, in the given order."""
    found = closure(sources, roots, packages)
    written = []
    for package in packages:
        names = sorted(found['types'][package])
        if not names:
            continue
        target = pathlib.Path(out) / package
        if target.exists():
            shutil.rmtree(target)
        files = []
        for name in names:
            source = interface_file(sources, f'{package}/{name}')
            relative = source.relative_to(pathlib.Path(sources) / package).as_posix()
            (target / relative).parent.mkdir(parents=True, exist_ok=True)
            shutil.copyfile(source, target / relative)
            files.append(relative)
        shutil.copyfile(pathlib.Path(sources) / package / 'package.xml', target / 'package.xml')
        (target / 'CMakeLists.txt').write_text(
            cmake_lists(package, files, found['dependencies'][package]))
        written.append(package)
    return written


def main(argv=None):
    """Write or list the subset."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('--list', action='store_true', help='print the closure only')
    parser.add_argument('--types', type=pathlib.Path, default=TYPES)
    parser.add_argument('sources', type=pathlib.Path)
    parser.add_argument('rest', nargs='+', help='[OUT] PACKAGE...')
    args = parser.parse_args(argv)
    try:
        roots = read_types(args.types)
        if args.list:
            found = closure(args.sources, roots, args.rest)
            for package in args.rest:
                for name in sorted(found['types'][package]):
                    print(f'{package}/{name}')
            return 0
        if len(args.rest) < 2:
            parser.error('give OUT and at least one PACKAGE')
        for package in write_subset(args.sources, args.rest[0], roots, args.rest[1:]):
            print(package)
    except (SubsetError, OSError) as error:
        print(f'interface_subset: error: {error}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
