# Local Ray: one worker per core.
address: null        # null: start Ray here; "auto" or "ray://host:10001": join a running cluster
num_cpus: null       # null: all cores (local only)
force_num_cpus: false  # true: accept num_cpus above this machine's cores
max_retries: 3       # a failed task (worker crash) is retried this often
max_in_flight: null  # null: 2 x cluster CPUs (back-pressure)
connect_timeout: 30  # s, for a ray.address: an unreachable cluster fails with one line after this
