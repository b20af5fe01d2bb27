"""``python -m harness ...`` (and ``torchrun --nproc_per_node N -m harness train ...``): the CLI."""
import sys

from harness.cli import main

sys.exit(main())
