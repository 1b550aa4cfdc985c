"""
Named, ordered registries of the planner's replaceable parts (metrics, postures, checks).

A ``Registry`` maps names to entries in registration order. Modules that define a part
register it where it is defined (``@REGISTRY.register('name')``); the stages iterate over the
registry or look a part up by name, so adding a part is one module and one registration.
"""

from quadgrasp_core.errors import ParameterError


class Registry:
    """
    Entries of one kind by name, in registration order.

    Parameters
    ----------
    kind : str
        What the entries are, for messages ('ranking metric', 'posture generator', ...).

    """

    def __init__(self, kind):
        self.kind = str(kind)
        self._entries = {}

    def register(self, name, entry=None, *, replace=False):
        """
        Register ``entry`` under ``name``; without ``entry``, return a decorator that does.

        Raises ``ParameterError`` when ``name`` is taken (unless ``replace``) or not a
        non-empty string.
        """
        if not isinstance(name, str) or not name:
            raise ParameterError(f'a {self.kind} needs a non-empty string name, got {name!r}')

        def add(value):
            if name in self._entries and not replace:
                raise ParameterError(f'a {self.kind} named {name!r} is already registered')
            self._entries[name] = value
            return value
        return add if entry is None else add(entry)

    def unregister(self, name):
        """Remove the entry ``name`` (``ParameterError`` when there is none)."""
        self[name]
        del self._entries[name]

    def __getitem__(self, name):
        """Return the entry ``name``; ``ParameterError`` naming the known ones otherwise."""
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise ParameterError(f'unknown {self.kind} {name!r}; known: '
                                 f'{", ".join(self._entries) or "none"}') from None

    def __contains__(self, name):
        """Return True when an entry is registered under ``name`` (False for unhashable ones)."""
        try:
            return name in self._entries
        except TypeError:
            return False

    def __iter__(self):
        """Iterate over the names in registration order."""
        return iter(list(self._entries))

    def __len__(self):
        """Return the number of entries."""
        return len(self._entries)

    def names(self):
        """Return the names as a tuple, in registration order."""
        return tuple(self._entries)

    def items(self):
        """Return (name, entry) pairs as a tuple, in registration order."""
        return tuple(self._entries.items())
