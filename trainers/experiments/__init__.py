"""The suites: the thesis reproduction and its companions as records (``thesis``), their runs
(``reproduce``), tables and reports (``results``, ``report``), and sweeps on Ray (``sweep``,
``ray_driver``)."""
