"""One module per `statrack` subcommand: `add_parser(subparsers)` and `run(args) -> exit code`."""
