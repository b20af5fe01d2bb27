"""The exceptions the CLI reports as one line (bad input, missing prerequisites), never as a traceback."""
from harness.backends import BackendError
from harness.ceiling import ForkError
from harness.config import ConfigError
from harness.evaluator import PolicyError, RowsError
from harness.registry import PluginError, UnknownName
from harness.repro import ReproMismatch
from harness.store import ArtefactError
from harness.tables import TableError
from harness.text import TextEncoderError
from methods.base import GuidanceError
from suites.base import DemoFileError

USER_ERRORS = (ConfigError, TableError, TextEncoderError, GuidanceError, FileNotFoundError, ImportError, UnknownName,
               ArtefactError, PolicyError, RowsError, ReproMismatch, PluginError,
               BackendError, DemoFileError, ForkError)
