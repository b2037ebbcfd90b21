"""The root of every error a user's input can cause, and the maps package's own."""


class BeliefbotError(Exception):
    """Base of the per-package error roots; the CLI prints these as one line and exits 2."""


class MapError(BeliefbotError):
    """A map or world file that cannot be used: names the file, the field and what was expected."""
