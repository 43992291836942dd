"""Pure mathematics of the flatness-based MPC: no I/O, no threads.

Flat mapping (``flatness``), input constraint sets (``input_sets``, ``zonotope``,
``polytope``, ``approximation``), discrete models, the MPCs and the references.
"""
