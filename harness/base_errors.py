"""The exceptions the CLI reports as one line (bad input, missing prerequisites), never as a traceback."""
from harness.analysis.tables import TableError
from harness.protocol.config import ConfigError
from harness.protocol.registry import PluginError, UnknownName
from harness.protocol.store import ArtefactError
from harness.scale.backends import BackendError
from harness.scale.repro import ReproMismatch
from harness.stages.ceiling import ForkError
from harness.stages.evaluator import PolicyError, RowsError
from harness.stages.text import TextEncoderError
from methods.base import GuidanceError
from suites.base import DemoFileError

USER_ERRORS = (ConfigError, TableError, TextEncoderError, GuidanceError, FileNotFoundError, ImportError, UnknownName,
               ArtefactError, PolicyError, RowsError, ReproMismatch, PluginError,
               BackendError, DemoFileError, ForkError)
