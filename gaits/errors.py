"""The project's error type: one clear line for the user, raised by every package."""


class MusclegaitError(Exception):
    """A problem with the user's input (file, option, name); the CLI prints it as one line."""


class FormatError(MusclegaitError):
    """A malformed input file; the message names file, line and item."""

    def __init__(self, path, line, item, problem):
        self.path, self.line, self.item, self.problem = str(path), line, item, problem
        where = f"{self.path}:{line}" if line else self.path
        super().__init__(f"{where}: {item}: {problem}" if item else f"{where}: {problem}")
