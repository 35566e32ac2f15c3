"""One module per `madpo` command, each defining its command function(s); harness/cli.py registers them
on the app, so no command module imports the command line."""
