"""Scale-out: sweeps of cells, reproduction plans and their estimates, the local and Ray backends, the
reproducibility check and the latency benchmark. Imports ``protocol`` and ``stages``."""
