"""The ``tacter`` command line. Each subcommand lives in ``cmd_<name>.py`` with
``register(subparsers)``; :mod:`tacter_ctrl.cli.main` discovers them."""
