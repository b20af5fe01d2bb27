"""From episode rows to what a paper shows: tables, the paper's table and figure specs, the claims'
verdicts, paired comparisons and power plans (``compare``), the HTML report and ``harness runs``.
Imports ``protocol``, ``stages`` and ``scale``; only the CLI imports it."""
