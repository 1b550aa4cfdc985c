"""
Share the IDL parse trees between the rosidl generators of an interface build (set-up only).

Each rosidl generator (C, type supports, type descriptions, Python) is a process of its own that
parses every ``.idl`` file of the package again with lark's Earley parser: more than half of the
generation time. With ``QUADGRASP_IDL_CACHE`` set to a folder, the first process that parses an
IDL text keeps the parse tree there (pickled, keyed by the sha256 of the text, the grammar and
the lark version) and the others load it; the generators then work on the same tree they would
have parsed, so their output is unchanged (docs/setup.md compares it file by file).
scripts/interfaces.sh puts this folder on ``PYTHONPATH`` for the builds; nothing else uses it.
"""

import hashlib
import importlib.abc
import importlib.machinery
import os
import pickle
import sys
import tempfile

TARGET = 'rosidl_parser.parser'


def _cached(parse, folder, salt):
    """Return ``parse`` (idl text -> lark tree) with its trees kept in a folder."""
    def get_ast_from_idl_string(idl_string):
        key = hashlib.sha256(salt + idl_string.encode('utf-8')).hexdigest()
        path = os.path.join(folder, f'{key}.pickle')
        try:
            with open(path, 'rb') as stream:
                return pickle.load(stream)
        except (OSError, EOFError, pickle.UnpicklingError):
            pass
        tree = parse(idl_string)
        os.makedirs(folder, exist_ok=True)
        handle, scratch = tempfile.mkstemp(dir=folder, suffix='.tmp')
        with os.fdopen(handle, 'wb') as stream:
            pickle.dump(tree, stream, protocol=pickle.HIGHEST_PROTOCOL)
        os.replace(scratch, path)
        return tree
    return get_ast_from_idl_string


class _Patch(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Load rosidl_parser.parser as usual, then route its parsing through the cache."""

    def __init__(self, folder):
        self.folder = folder
        self.loader = None

    def find_spec(self, name, path, target=None):
        """Find the real module and wrap its loader."""
        if name != TARGET or self.loader is not None:
            return None
        spec = importlib.machinery.PathFinder.find_spec(name, path)
        if spec is None or spec.loader is None:
            return None
        self.loader = spec.loader
        spec.loader = self
        return spec

    def create_module(self, spec):
        """Create the module as the real loader does."""
        return self.loader.create_module(spec)

    def exec_module(self, module):
        """Run the module, then wrap its parse function."""
        self.loader.exec_module(module)
        # The module imports lark; its version and the grammar are part of the key.
        salt = f'{sys.modules["lark"].__version__}\n{module.grammar}\n'.encode('utf-8')
        module.get_ast_from_idl_string = _cached(module.get_ast_from_idl_string, self.folder,
                                                 salt)


if os.environ.get('QUADGRASP_IDL_CACHE'):
    sys.meta_path.insert(0, _Patch(os.environ['QUADGRASP_IDL_CACHE']))
