"""One module per ``robot-app`` subcommand: ``add_parser(sub)`` and ``run(args)``."""
