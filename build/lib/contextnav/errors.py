"""User-facing CLI errors (kept apart from cli.py so ``python -m contextnav.cli`` sees one class)."""


class CliError(Exception):
    """A user-facing failure: printed as one line, exit code 2."""
