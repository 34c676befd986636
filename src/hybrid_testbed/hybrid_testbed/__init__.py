"""hybrid_testbed: the bringup package.

The testbed launcher (``hybrid-testbed``), its configs, evaluation (``hybrid-evaluate``) and MCAP recording
(``hybrid-record``).  It sits on top of every other package of the suite; nothing imports it back.
"""
