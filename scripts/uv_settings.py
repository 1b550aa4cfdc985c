#!/usr/bin/env python3
"""
Print the environment that makes ``uv pip install`` use the same package sources as pip.

uv does not read pip's configuration. This reads it (``python -m pip config list``: the files
and the ``PIP_*`` variables, the variables winning, the ``install`` section over ``global``) and
prints ``export`` lines for the settings uv has an equivalent of: index-url, extra-index-url,
find-links, no-index, constraint, cert, trusted-host. uv resolves across all indexes as pip does
(``UV_INDEX_STRATEGY=unsafe-best-match``). Settings that uv has no equivalent of are named on
stderr; the caller falls back to pip when uv fails.

    eval "$(python scripts/uv_settings.py)"
"""

import ast
import shlex
import subprocess
import sys

# pip setting -> (uv variable, separator of several values)
EQUIVALENTS = {
    'index-url': ('UV_DEFAULT_INDEX', ' '),
    'extra-index-url': ('UV_EXTRA_INDEX_URL', ' '),
    'find-links': ('UV_FIND_LINKS', ','),
    'constraint': ('UV_CONSTRAINT', ' '),
    'trusted-host': ('UV_INSECURE_HOST', ' '),
    'cert': ('SSL_CERT_FILE', None),
    'no-index': ('UV_NO_INDEX', None),
}
# pip settings without effect on what is installed from where.
IGNORED = {'disable-pip-version-check', 'default-timeout', 'timeout', 'no-input', 'progress-bar',
           'quiet', 'verbose', 'no-color', 'root-user-action', 'no-compile', 'cache-dir',
           'no-cache-dir', 'retries'}
# Later sources override earlier ones.
PRECEDENCE = ('global', 'install', ':env:')


def pip_settings(python):
    """Return pip's effective settings for ``pip install`` as {name: value}."""
    listing = subprocess.run([python, '-m', 'pip', 'config', 'list'], check=True,
                             capture_output=True, text=True).stdout
    found = {}
    for line in listing.splitlines():
        key, _, value = line.partition('=')
        section, _, name = key.rpartition('.')
        if section in PRECEDENCE and value:
            found[(PRECEDENCE.index(section), name)] = ast.literal_eval(value)
    return {name: value for (_, name), value in sorted(found.items())}


def uv_environment(settings):
    """Return ({variable: value}, [pip settings uv has no equivalent of])."""
    environment = {'UV_INDEX_STRATEGY': 'unsafe-best-match'}
    unsupported = []
    for name, value in settings.items():
        if name in EQUIVALENTS:
            variable, separator = EQUIVALENTS[name]
            parts = value.split()
            environment[variable] = separator.join(parts) if separator else value
        elif name not in IGNORED:
            unsupported.append(name)
    if environment.get('UV_NO_INDEX', '').lower() not in ('', '1', 'true', 'yes', 'on'):
        del environment['UV_NO_INDEX']
    return environment, unsupported


def main():
    """Print the export lines; name the unsupported settings on stderr."""
    environment, unsupported = uv_environment(pip_settings(sys.executable))
    for variable, value in sorted(environment.items()):
        print(f'export {variable}={shlex.quote(value)}')
    if unsupported:
        print(f'uv_settings: pip settings without a uv equivalent: {", ".join(unsupported)}',
              file=sys.stderr)
    return 0


if __name__ == '__main__':
    sys.exit(main())
