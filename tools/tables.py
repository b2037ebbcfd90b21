"""The table printer for the commands: beliefbot.behaviors.tables (the project's one), importable
from here as well, since the commands that print rows of figures have imported it from here."""

from beliefbot.behaviors.tables import print_table, text_table

__all__ = ["print_table", "text_table"]
