"""End-to-end tests of the failure classes of bad input, faults and misuse (issue 11).

One module per area: ``test_import.py`` (capture import and split loading),
``test_training.py`` (checkpoints, resume, config values, sweep summaries),
``test_maths.py`` (mixtures, the point bound, the model's input space),
``test_tracking.py`` (the MLflow store, servers, concurrent jobs), ``test_disk.py``
(full disks, on a tmpfs where the machine allows it) and ``test_paths.py`` (names that
become paths).
"""
