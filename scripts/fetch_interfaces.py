#!/usr/bin/env python3
"""
Fetch the pinned upstream interface packages of the MoveIt servers and verify their content.

Reads ``scripts/moveit_interfaces.lock`` (package, version, GitHub repository, commit, content
hash), downloads ``<base>/<repository>/archive/<commit>.tar.gz`` for each package (base
``https://github.com``, or ``QUADGRASP_INTERFACES_URL`` / ``--url``: a mirror laid out the same
way, ``file://`` included), unpacks it safely and checks its content hash before the package is
moved to ``<dest>/<package>``. A package already in ``<dest>`` with the right hash is kept. Any
mismatch or download failure is an error naming the package, the URL and both hashes; nothing
unverified is left in ``<dest>``.

The content hash is the sha256 of the ``sha256sum``-style manifest (``<sha256>  <path>`` lines,
sorted by path in byte order) of the package's regular files, paths with a component starting
with a dot left out: independent of how the archive was packed, and reproducible with coreutils
(docs/setup.md). Standard library only: it runs before anything is installed.

    fetch_interfaces.py DEST            # fetch and verify every package of the lock into DEST
    fetch_interfaces.py --hash DIR...   # print the content hash of each package folder
    fetch_interfaces.py --archive SRC OUT  # write OUT/<repository>/archive/<commit>.tar.gz from
                                        # the package folders in SRC (a mirror for --url)
"""

import argparse
import gzip
import hashlib
import io
import os
import pathlib
import shutil
import sys
import tarfile
import tempfile
import urllib.error
import urllib.request

LOCK = pathlib.Path(__file__).resolve().with_name('moveit_interfaces.lock')
DEFAULT_URL = 'https://github.com'
# Seconds allowed for one download to answer.
DOWNLOAD_TIMEOUT = 60.0


class FetchError(Exception):
    """A package could not be fetched or did not match its pinned content."""


def read_lock(path=LOCK):
    """
    Return the pinned packages of a lock file, in build order.

    Parameters
    ----------
    path : pathlib.Path
        Lock file: one ``package version repository commit sha256`` line per package.

    Returns
    -------
    list of dict
        Keys ``name``, ``version``, ``repository``, ``commit``, ``sha256``.

    """
    packages = []
    for number, line in enumerate(pathlib.Path(path).read_text().splitlines(), 1):
        fields = line.split('#', 1)[0].split()
        if not fields:
            continue
        if len(fields) != 5:
            raise FetchError(f'{path}:{number}: expected 5 fields, got {len(fields)}')
        packages.append(dict(zip(('name', 'version', 'repository', 'commit', 'sha256'), fields)))
    return packages


def archive_url(base, package):
    """Return the URL of a package's archive under a base URL (GitHub's archive layout)."""
    return f'{base.rstrip("/")}/{package["repository"]}/archive/{package["commit"]}.tar.gz'


def _package_files(folder):
    """Return the relative paths of the hashed files of a folder, sorted in byte order."""
    folder = pathlib.Path(folder)
    paths = []
    for path in folder.rglob('*'):
        relative = path.relative_to(folder)
        if any(part.startswith('.') for part in relative.parts) or not path.is_file():
            continue
        paths.append(relative.as_posix())
    return sorted(paths, key=os.fsencode)


def content_hash(folder):
    """
    Return the content hash of a package folder.

    Parameters
    ----------
    folder : pathlib.Path
        Package folder (the one that holds ``package.xml``).

    Returns
    -------
    str
        sha256 (hex) of the ``sha256sum``-style manifest of the folder's files.

    """
    manifest = hashlib.sha256()
    for relative in _package_files(folder):
        digest = hashlib.sha256(pathlib.Path(folder, relative).read_bytes()).hexdigest()
        manifest.update(f'{digest}  {relative}\n'.encode())
    return manifest.hexdigest()


def _download(url):
    """Return the bytes at a URL, or raise FetchError saying why not."""
    try:
        with urllib.request.urlopen(url, timeout=DOWNLOAD_TIMEOUT) as answer:
            return answer.read()
    except (urllib.error.URLError, OSError, ValueError) as error:
        raise FetchError(f'cannot download {url}: {error}') from error


def _unpack(data, url, into):
    """Unpack a .tar.gz archive of one top folder into a folder; return that top folder."""
    try:
        with tarfile.open(fileobj=io.BytesIO(data), mode='r:gz') as archive:
            tops = {pathlib.PurePosixPath(member.name).parts[0]
                    for member in archive.getmembers() if member.name not in ('', '.')}
            if len(tops) != 1:
                raise FetchError(f'{url}: expected one top folder in the archive, found '
                                 f'{sorted(tops)[:5]}')
            archive.extractall(into, filter='data')
    except tarfile.FilterError as error:
        raise FetchError(f'{url}: unsafe archive refused ({error})') from error
    except (tarfile.TarError, EOFError, OSError) as error:
        raise FetchError(f'{url}: not a readable .tar.gz archive ({error})') from error
    return pathlib.Path(into, tops.pop())


def fetch(dest, base=None, lock=LOCK, log=print):
    """
    Fetch, verify and place every package of a lock into a folder.

    Parameters
    ----------
    dest : pathlib.Path
        Folder that receives ``<dest>/<package>`` for each package.
    base : str or None
        Base URL of the archives; None: ``QUADGRASP_INTERFACES_URL``, else GitHub.
    lock : pathlib.Path
        Lock file (``read_lock``).
    log : callable
        Receives one line per package.

    Returns
    -------
    list of pathlib.Path
        The package folders, in build order.

    """
    base = base or os.environ.get('QUADGRASP_INTERFACES_URL') or DEFAULT_URL
    dest = pathlib.Path(dest)
    dest.mkdir(parents=True, exist_ok=True)
    folders = []
    for package in read_lock(lock):
        target = dest / package['name']
        if target.is_dir() and content_hash(target) == package['sha256']:
            log(f'{package["name"]} {package["version"]}: verified copy in {target}')
            folders.append(target)
            continue
        url = archive_url(base, package)
        with tempfile.TemporaryDirectory(dir=dest, prefix='.fetch-') as scratch:
            top = _unpack(_download(url), url, scratch)
            found = content_hash(top)
            if found != package['sha256']:
                raise FetchError(
                    f'checksum mismatch for {package["name"]} {package["version"]} from {url}: '
                    f'expected content sha256 {package["sha256"]}, got {found}')
            if target.exists():
                shutil.rmtree(target)
            top.rename(target)
        log(f'{package["name"]} {package["version"]}: fetched and verified from {url}')
        folders.append(target)
    return folders


def write_archives(sources, out, lock=LOCK):
    """
    Write the archives of a mirror from package folders, in GitHub's archive layout.

    Parameters
    ----------
    sources : pathlib.Path
        Folder with one sub-folder per package of the lock.
    out : pathlib.Path
        Mirror root: receives ``<repository>/archive/<commit>.tar.gz``.
    lock : pathlib.Path
        Lock file (``read_lock``).

    Returns
    -------
    list of pathlib.Path
        The archives written.

    """
    written = []
    for package in read_lock(lock):
        folder = pathlib.Path(sources, package['name'])
        if not (folder / 'package.xml').is_file():
            raise FetchError(f'{folder} is not a package folder (no package.xml)')
        top = f'{package["repository"].split("/")[-1]}-{package["commit"]}'
        path = pathlib.Path(out, package['repository'], 'archive', f'{package["commit"]}.tar.gz')
        path.parent.mkdir(parents=True, exist_ok=True)
        buffer = io.BytesIO()
        with tarfile.open(fileobj=buffer, mode='w', format=tarfile.PAX_FORMAT) as archive:
            for relative in _package_files(folder):
                info = archive.gettarinfo(folder / relative, f'{top}/{relative}')
                info.uid = info.gid = 0
                info.uname = info.gname = ''
                info.mtime = 0
                with open(folder / relative, 'rb') as stream:
                    archive.addfile(info, stream)
        path.write_bytes(gzip.compress(buffer.getvalue(), mtime=0))
        written.append(path)
    return written


def main(argv=None):
    """Run the command line; return the exit status."""
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0].strip())
    parser.add_argument('dest', nargs='?', type=pathlib.Path,
                        help='folder that receives one folder per package')
    parser.add_argument('--url', help='base URL of the archives (default: '
                        '$QUADGRASP_INTERFACES_URL, else https://github.com)')
    parser.add_argument('--lock', type=pathlib.Path, default=LOCK, help='lock file')
    parser.add_argument('--hash', type=pathlib.Path, nargs='+', metavar='DIR',
                        help='print the content hash of each package folder and exit')
    parser.add_argument('--archive', type=pathlib.Path, nargs=2, metavar=('SRC', 'OUT'),
                        help='write the archives of a mirror from package folders and exit')
    args = parser.parse_args(argv)
    try:
        if args.hash:
            for folder in args.hash:
                print(content_hash(folder))
        elif args.archive:
            for path in write_archives(*args.archive, lock=args.lock):
                print(path)
        elif args.dest:
            fetch(args.dest, args.url, args.lock,
                  log=lambda line: print(f'fetch_interfaces: {line}'))
        else:
            parser.error('give DEST, --hash DIR or --archive SRC OUT')
    except FetchError as error:
        print(f'fetch_interfaces: error: {error}', file=sys.stderr)
        return 1
    return 0


if __name__ == '__main__':
    sys.exit(main())
