"""The Learner's mathematics, pure: Beta posteriors and HDIs, the decision policy, the
comparison rules, allocation, the one decision step, the planner and its simulations.

Nothing here touches the bus, a database, a process or the clock.
"""
