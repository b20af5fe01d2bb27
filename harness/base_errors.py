"""The exceptions the CLI reports as one line (bad input, missing prerequisites), never as a traceback."""
from harness.config import ConfigError
from harness.tables import TableError
from harness.text import TextEncoderError
from harness.registry import UnknownName
from methods.base import GuidanceError

USER_ERRORS = (ConfigError, TableError, TextEncoderError, GuidanceError, FileNotFoundError, ImportError, UnknownName)
