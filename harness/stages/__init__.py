"""The stages, in the order data flows through them: demos and chunked samples (``data``, ``text``), the
tokenizer, the one trainer, the cached stage runner (``pipeline``), the evaluator and its metrics, the
ceilings and recordings, and the worker processes they share (``procs``). Imports only ``protocol``."""
