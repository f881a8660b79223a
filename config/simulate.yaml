# A partial daemon config for trying pchps on a desktop or a VM: `pchps run --simulate --config config/simulate.yaml`.
# Everything not named here keeps its default. A machine without a real-time kernel or SCHED_FIFO stalls now
# and then for a few milliseconds, and the default frame timeout (3 cycles) rightly latches "frames lost";
# here a source may be silent for 20 cycles (20 ms) before it counts as lost. Do not use on a press.
limits:
  stale_cycles: 20  # [cycles] [1, 100] a source with no valid frame for longer is lost (default 3)
