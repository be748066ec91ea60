# abs-node as a service (installed to /etc/abs-node/abs_node.yaml by deploy/install.sh).
# Everything not set here has the defaults of configs/abs_node.yaml. The interface and
# channel come from the unit (abs-node@can0: --interface socketcan --channel can0).
clock: wall
period_ms: 5.0
deadline_ms: 2.0

realtime:
  sched_fifo: true          # needs LimitRTPRIO (the unit sets it) or root
  priority: 80
  cpu: null                 # e.g. 1 to pin the loop to a core kept free (isolcpus=1)
  gc: freeze                # freeze | disable | normal
  lock_memory: true         # mlockall; needs LimitMEMLOCK (the unit sets it)

supervisor:
  recovery: latched         # FAULT holds until standstill, pedal released, inputs good for recovery_s

# Authenticated valve commands (README "Spoofed frames and authenticated commands"): put the
# key in /etc/abs-node/cmd.key (mode 600, root), uncomment LoadCredential= in the unit.
security:
  authenticate_commands: false
  key_file: ${CREDENTIALS_DIRECTORY}/cmd.key      # systemd's copy of /etc/abs-node/cmd.key
  freshness_file: /var/lib/abs-node/freshness     # StateDirectory of the unit
