"""
Tests of scripts/fetch_interfaces.py: pinned archives fetched over HTTP, verified, placed.

The archives are served from a temporary folder by ``http.server`` on localhost in a thread,
laid out as GitHub serves them (``<owner>/<repo>/archive/<commit>.tar.gz``, one top folder
``<repo>-<commit>/``), and the script runs as the set-up runs it, in its own process. Expected
content hashes come from the coreutils pipeline of docs/setup.md, not from the script.
"""

import functools
import http.server
import io
import os
import pathlib
import subprocess
import sys
import tarfile
import threading

import pytest

REPO_ROOT = pathlib.Path(__file__).resolve().parents[1]
SCRIPT = REPO_ROOT / 'scripts' / 'fetch_interfaces.py'
LOCK = REPO_ROOT / 'scripts' / 'moveit_interfaces.lock'
SHARED_SOURCES = pathlib.Path(os.environ.get(
    'QUADGRASP_ROS_INTERFACES', REPO_ROOT.parent / 'shared' / 'ros-interfaces'))
# The documented pipeline (docs/setup.md), run in a package folder.
COREUTILS_HASH = ("find . -type f -not -path '*/.*' | sed 's|^\\./||' | LC_ALL=C sort "
                  "| xargs -d '\\n' sha256sum | sha256sum")
# Files of two small packages: relative path -> content. Dot-files are in the archive (as in
# GitHub's) but not in the content hash.
PACKAGES = {
    'alpha_msgs': {'package.xml': '<package><name>alpha_msgs</name></package>\n',
                   'msg/Alpha.msg': 'float64 x\n', 'msg/Beta.msg': 'string name\n',
                   'CMakeLists.txt': 'project(alpha_msgs)\n', '.gitignore': 'build/\n'},
    'beta_msgs': {'package.xml': '<package><name>beta_msgs</name></package>\n',
                  'srv/Get.srv': 'int32 a\n---\nint32 b\n', 'README': 'beta\n',
                  '.github/workflows/ci.yaml': 'on: push\n'},
}
COMMITS = {'alpha_msgs': 'a' * 40, 'beta_msgs': 'b' * 40}


def coreutils_hash(folder):
    """Return the content hash of a folder computed with sha256sum, find and sort."""
    answer = subprocess.run(COREUTILS_HASH, shell=True, cwd=folder, check=True,
                            capture_output=True, text=True)
    return answer.stdout.split()[0]


def write_tree(root, files):
    """Write {relative path: text} under a folder."""
    for relative, text in files.items():
        path = root / relative
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text)


def write_archive(path, top, files, extra_members=()):
    """Write a .tar.gz with one top folder holding {relative path: text} and extra members."""
    path.parent.mkdir(parents=True, exist_ok=True)
    with tarfile.open(path, 'w:gz') as archive:
        for relative, text in [*files.items(), *extra_members]:
            data = text.encode()
            info = tarfile.TarInfo(f'{top}/{relative}')
            info.size = len(data)
            archive.addfile(info, io.BytesIO(data))


@pytest.fixture
def mirror(tmp_path):
    """Yield (served folder, base URL, lock file) of a mirror of the two packages."""
    served = tmp_path / 'served'
    lines = []
    for name, files in PACKAGES.items():
        source = tmp_path / 'sources' / name
        write_tree(source, files)
        repository = f'example/{name}'
        lines.append(f'{name} 1.0.0 {repository} {COMMITS[name]} {coreutils_hash(source)}')
        write_archive(served / repository / 'archive' / f'{COMMITS[name]}.tar.gz',
                      f'{name}-{COMMITS[name]}', files)
    lock = tmp_path / 'test.lock'
    lock.write_text('# test lock\n' + '\n'.join(lines) + '\n')
    handler = functools.partial(QuietHandler, directory=str(served))
    server = http.server.ThreadingHTTPServer(('127.0.0.1', 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        yield served, f'http://127.0.0.1:{server.server_address[1]}', lock
    finally:
        server.shutdown()
        server.server_close()


class QuietHandler(http.server.SimpleHTTPRequestHandler):
    """Serve files without logging each request to stderr."""

    def log_message(self, *args):
        """Log nothing."""


def run_fetch(*args, env=None):
    """Run the script in its own process; return the completed process."""
    environment = dict(os.environ)
    environment.pop('QUADGRASP_INTERFACES_URL', None)
    environment.update(env or {})
    return subprocess.run([sys.executable, str(SCRIPT), *map(str, args)], env=environment,
                          capture_output=True, text=True, timeout=120)


def test_fetch_verifies_and_places_every_package(mirror, tmp_path):
    _, url, lock = mirror
    dest = tmp_path / 'dest'
    answer = run_fetch(dest, '--url', url, '--lock', lock)
    assert answer.returncode == 0, answer.stderr
    for name, files in PACKAGES.items():
        for relative, text in files.items():
            assert (dest / name / relative).read_text() == text
        assert f'{name} 1.0.0: fetched and verified from {url}/example/{name}' in answer.stdout
    assert sorted(path.name for path in dest.iterdir()) == sorted(PACKAGES)


def test_base_url_comes_from_the_environment(mirror, tmp_path):
    _, url, lock = mirror
    answer = run_fetch(tmp_path / 'dest', '--lock', lock, env={'QUADGRASP_INTERFACES_URL': url})
    assert answer.returncode == 0, answer.stderr
    assert (tmp_path / 'dest' / 'beta_msgs' / 'srv' / 'Get.srv').is_file()


def test_verified_copies_are_kept_without_downloading(mirror, tmp_path):
    served, url, lock = mirror
    dest = tmp_path / 'dest'
    assert run_fetch(dest, '--url', url, '--lock', lock).returncode == 0
    for archive in served.rglob('*.tar.gz'):
        archive.unlink()
    answer = run_fetch(dest, '--url', url, '--lock', lock)
    assert answer.returncode == 0, answer.stderr
    assert answer.stdout.count('verified copy in') == 2


def test_checksum_mismatch_fails_and_installs_nothing(mirror, tmp_path):
    served, url, lock = mirror
    tampered = dict(PACKAGES['beta_msgs'], **{'srv/Get.srv': 'int32 a\n---\nint64 b\n'})
    write_archive(served / 'example/beta_msgs/archive' / f'{COMMITS["beta_msgs"]}.tar.gz',
                  f'beta_msgs-{COMMITS["beta_msgs"]}', tampered)
    write_tree(tmp_path / 'tampered', tampered)
    dest = tmp_path / 'dest'
    answer = run_fetch(dest, '--url', url, '--lock', lock)
    assert answer.returncode == 1
    pinned = lock.read_text().split('beta_msgs 1.0.0')[1].split()[2]
    assert (f'checksum mismatch for beta_msgs 1.0.0 from {url}/example/beta_msgs/archive/'
            in answer.stderr)
    assert f'expected content sha256 {pinned}, got {coreutils_hash(tmp_path / "tampered")}' \
        in answer.stderr
    assert not (dest / 'beta_msgs').exists()
    assert [path.name for path in dest.iterdir()] == ['alpha_msgs']


def test_missing_archive_fails_naming_its_url(mirror, tmp_path):
    served, url, lock = mirror
    (served / 'example/alpha_msgs/archive' / f'{COMMITS["alpha_msgs"]}.tar.gz').unlink()
    answer = run_fetch(tmp_path / 'dest', '--url', url, '--lock', lock)
    assert answer.returncode == 1
    assert f'cannot download {url}/example/alpha_msgs/archive/{COMMITS["alpha_msgs"]}.tar.gz' \
        in answer.stderr
    assert '404' in answer.stderr


def test_archive_escaping_its_folder_is_refused(mirror, tmp_path):
    served, url, lock = mirror
    write_archive(served / 'example/alpha_msgs/archive' / f'{COMMITS["alpha_msgs"]}.tar.gz',
                  f'alpha_msgs-{COMMITS["alpha_msgs"]}', PACKAGES['alpha_msgs'],
                  extra_members=[('../../../escaped.txt', 'x\n')])
    answer = run_fetch(tmp_path / 'dest', '--url', url, '--lock', lock)
    assert answer.returncode == 1
    assert f'{url}/example/alpha_msgs/archive/{COMMITS["alpha_msgs"]}.tar.gz: unsafe archive ' \
        'refused' in answer.stderr
    assert not list(tmp_path.rglob('escaped.txt'))


def test_pins_are_the_content_of_the_sources_built_today():
    if not (SHARED_SOURCES / 'moveit_msgs' / 'package.xml').is_file():
        pytest.skip(f'no interface sources at {SHARED_SOURCES} to compare the pins with')
    for line in LOCK.read_text().splitlines():
        if line.startswith('#') or not line.strip():
            continue
        name, version, _, commit, pinned = line.split()
        assert len(commit) == 40
        package_xml = (SHARED_SOURCES / name / 'package.xml').read_text()
        assert f'<version>{version}</version>' in package_xml
        assert coreutils_hash(SHARED_SOURCES / name) == pinned, name


def test_real_lock_round_trips_through_a_served_mirror(tmp_path):
    if not (SHARED_SOURCES / 'moveit_msgs' / 'package.xml').is_file():
        pytest.skip(f'no interface sources at {SHARED_SOURCES} to make the archives from')
    served = tmp_path / 'served'
    made = run_fetch('--archive', SHARED_SOURCES, served)
    assert made.returncode == 0, made.stderr
    handler = functools.partial(QuietHandler, directory=str(served))
    server = http.server.ThreadingHTTPServer(('127.0.0.1', 0), handler)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    try:
        url = f'http://127.0.0.1:{server.server_address[1]}'
        answer = run_fetch(tmp_path / 'dest', '--url', url)
    finally:
        server.shutdown()
        server.server_close()
    assert answer.returncode == 0, answer.stderr
    for name in ('octomap_msgs', 'object_recognition_msgs', 'moveit_msgs', 'grasping_msgs'):
        assert coreutils_hash(tmp_path / 'dest' / name) == coreutils_hash(SHARED_SOURCES / name)
