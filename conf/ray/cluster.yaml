# Join a running Ray cluster (`ray start --head` on one machine, `ray start --address=<head>:6379` on others).
address: auto
num_cpus: null
force_num_cpus: false  # true: accept num_cpus above this machine's cores
max_retries: 3
max_in_flight: null
connect_timeout: 30   # s: an unreachable ray.address fails with one line after this
