# SPDX-License-Identifier: GPL-3.0-or-later
"""Exceptions shared by the core, the glue and the command line.

Every message names the file or datablock and the problem, so that a user or
a pipeline log can act on it without reading a traceback.
"""


class BumpKitError(Exception):
    """Base class: a problem with the user's input, reported without a traceback."""


class ImageReadError(BumpKitError):
    """A missing, truncated, unsupported or unreadable image."""


class InvalidImageError(BumpKitError):
    """An image that was read but holds unusable data (empty, NaN, infinite)."""


class OutputExistsError(BumpKitError):
    """Refusing to replace an existing file or datablock without being asked."""


class OutputWriteError(BumpKitError):
    """An output that could not be written completely (full disk, no permission,
    a folder in the way, a name too long, a write that did not read back)."""


class MeshError(BumpKitError):
    """A mesh that cannot be processed (no UVs, no faces, ...)."""


class Interrupted(BaseException):
    """The run was stopped by SIGINT (Ctrl-C) or SIGTERM.

    A BaseException like KeyboardInterrupt, so that no ``except Exception``
    turns a stop into a reported input failure. ``exit_code`` is the shell's
    128 + signal number: 130 for SIGINT, 143 for SIGTERM.
    """

    def __init__(self, signum=2):
        super().__init__(f"interrupted by signal {signum}")
        self.signum = int(signum)

    @property
    def exit_code(self):
        return 128 + self.signum


def check_choice(value, allowed, what, error=BumpKitError):
    """Raise ``error`` "unknown WHAT 'value'; use one of A, B" unless ``value`` is in ``allowed``."""
    if value not in allowed:
        raise error(f"unknown {what} {value!r}; use one of {', '.join(str(a) for a in allowed)}")
    return value


def check_choices(values, allowed, what, error=BumpKitError):
    """Raise ``error`` "unknown WHAT 'value'; use some of A, B" for the first of ``values`` not in ``allowed``."""
    for value in values:
        if value not in allowed:
            raise error(f"unknown {what} {value!r}; use some of {', '.join(str(a) for a in allowed)}")
    return values
