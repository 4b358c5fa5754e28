# A recorded bag's size: freeflyer launch --bag checks the free space of its disk against it.
/**:
  ros__parameters:
    bag:
      bytes_per_sim_second: 4.4e+5  # [B per simulated second] every topic, zstd chunks (bench/soak.py: 0.431 MB/s over 180 s, 2026-12-17)
      free_space_margin: 2.0        # warn when the disk has less than this many times the estimate free
