# Hydra's own logging off (as its `disabled`), binpick's logger left working: its `disabled` config would switch
# off every logger that exists already, the `binpick` one (binpick_core/log.py) included.
version: 1
root:
  level: ERROR
disable_existing_loggers: false
