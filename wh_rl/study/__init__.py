"""The studies: the orchestration behind ``tools/`` (argument sets, training and scoring many runs, their
records and reports), kept apart from the library the way TorchRL keeps ``sota-implementations/`` apart:
the Table 1 reproduction (``table1``, ``table1_report``, ``records``, ``curves``), the runner that trains
several runs a few at a time (``jobs``), and the dispatch study (``dispatch``, ``dispatch_report``)."""
