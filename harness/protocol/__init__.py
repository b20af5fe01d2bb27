"""The matched protocol: run configuration (``config``), the method and suite registry (``registry``),
the content-addressed run store (``store``) and the statistics every table and stopping rule uses
(``stats``). The lowest layer: it imports nothing else of the harness."""
