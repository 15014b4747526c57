"""One trial: its settings, phases, contacts made and broken, the record and its saved series."""
