"""The ``spheroplat`` command-line tool and its subcommands."""
