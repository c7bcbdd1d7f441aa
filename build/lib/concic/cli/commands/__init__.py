"""Subcommands of the ``concic`` CLI, one module each (see ``concic.cli``)."""
