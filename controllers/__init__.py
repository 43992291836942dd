"""Pure mathematics of the flatness-based MPC: no I/O, no threads.

Flat mapping (``flatness``), input constraint sets (``input_sets``, ``zonotope``,
``polytope``, ``approximation``), discrete models, the MPCs (FB-MPC's step in
``fbmpc``, its set-up in ``fbmpc_qp``, ``fbmpc_linear`` and ``fbmpc_lag``) and the
references.
"""
