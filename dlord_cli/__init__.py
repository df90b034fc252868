"""dlord's command line: commands, progress, messages. Each command module is thin."""
__version__ = "0.1.0"
