"""The ``vrbi`` command and its subcommands."""
