"""Balancing the pendulum: LQR design, state estimate, fixed-rate loop, safety supervisor.

Modules: `config` (BalanceConfig, configs/balance.yaml), `design` (continuous and
discrete LQR on `rig.plant.linearise_upright`, delay margin), `params` (where the design
plant comes from), `estimator` (filtered differences), `supervisor` (named stops),
`faults` (``--fault NAME@T`` for the simulated rig), `realtime` (SCHED_FIFO, mlockall,
timer slack, gc), `ticklog` (per-tick MCAP log), `loop` (`run_balance`). Importing this
package imports nothing heavy; python-control is loaded only inside the design functions.
"""
