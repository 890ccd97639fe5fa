# SPDX-License-Identifier: GPL-3.0-or-later
"""The project's typed errors: every one names what to fix (file, line, camera, effector, option)."""

from __future__ import annotations


class RetargetError(Exception):
    """Base class of every error the product raises on purpose."""


OPTION_REF = "{opt:"
"""How a message names an option: ``{opt:fps}``. Each front end words it (:meth:`InputError.text`)."""


def _option_refs(message: str):
    """(start, end, name) of every ``{opt:name}`` in message (a scan: ``re`` would cost ``import core`` 25 ms)."""
    i = message.find(OPTION_REF)
    while i >= 0:
        j = message.find("}", i)
        if j < 0:
            return
        yield i, j + 1, message[i + len(OPTION_REF):j]
        i = message.find(OPTION_REF, j)


def option_ref(name: str) -> str:
    """The placeholder naming option ``name`` in a message: ``option_ref("fps")`` -> ``"{opt:fps}"``."""
    return "{opt:" + name + "}"


def default_option_word(name: str) -> str:
    """How a message names an option when no front end words it: ``"option fps"``."""
    return f"option {name}"


class InputError(RetargetError, ValueError):
    """Bad input: a file, an argument or an array that cannot be used as it is.

    Parameters
    ----------
    message : str
        What is wrong and, where it helps, what to do about it. Options are named as ``{opt:<name>}``
        (:func:`option_ref`), never as a command-line flag or a panel label: each front end words them.
    path : str, optional
        The file the problem is in.
    where : str, optional
        The place inside it: ``"line 12"``, ``"[cam_01].matrix"``, ``"camera 'left'"``.
    option : str, optional
        The option (or input) to change: a SolveOptions field (``"fps"``) or a load_capture input
        (``"calibration"``, ``"tracks2d"``, ``"tracks3d"``, ``"bodyparts"``). Default: the first one the
        message names.
    """

    def __init__(self, message: str, path: str | None = None, where: str | None = None,
                 option: str | None = None):
        self.message = message
        self.path = None if path is None else str(path)
        self.where = where
        refs = self.options
        self.option = option if option is not None else (refs[0] if refs else None)
        super().__init__(self.__str__())

    @property
    def options(self) -> tuple:
        """Every option the message names, in order."""
        return tuple(dict.fromkeys(name for _, _, name in _option_refs(self.message)))

    def text(self, word=default_option_word) -> str:
        """The message with its place prefix, each ``{opt:name}`` replaced by ``word(name)``
        (the CLI: ``--name``, the Blender layer: the field's label)."""
        prefix = ""
        if self.path:
            prefix = self.path + (f", {self.where}" if self.where else "") + ": "
        elif self.where:
            prefix = self.where + ": "
        parts, last = [prefix], 0
        for start, end, name in _option_refs(self.message):
            parts += [self.message[last:start], word(name)]
            last = end
        return "".join(parts) + self.message[last:]

    def __str__(self) -> str:
        return self.text()


class FormatError(InputError):
    """A file that does not follow its documented format (docs/formats.md)."""


class CalibrationError(InputError):
    """A calibration that is malformed or degenerate (singular matrix, cameras at one place, ...)."""


class CaptureError(InputError):
    """A capture that cannot be solved (an effector never seen, an empty take, ...)."""


class BodyError(InputError):
    """A body description that is malformed or not physical (negative lengths, ...)."""


class Cancelled(RetargetError):
    """The work was stopped on request (Esc in Blender, a caller's progress callback); nothing was produced.

    The progress protocol of the core: every long function takes ``progress(fraction)`` (0..1, called often,
    also inside long stages) and lets an exception raised by the callback through unchanged; a caller cancels
    by raising ``Cancelled`` from its callback. The core keeps no state between calls, so nothing needs undoing.
    """
