"""Errors of the localization layer."""

from beliefbot.maps.errors import BeliefbotError


class LocalizationError(BeliefbotError):
    """Root of everything the localization layer raises for bad input."""
