"""The root of every error a user can cause (bad config, file, input). The CLI prints these
as one clear line; anything else is a bug and keeps its traceback."""


class StatrackError(Exception):
    """An error caused by what the user gave us; its message says what is wrong."""
