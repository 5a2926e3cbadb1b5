"""The gocmpc command line (installed as package ``gocmpc_cli``; entry point ``gocmpc``)."""
