# The live view's Foxglove WebSocket server (nodes/foxglove_bridge.py; ours).
/**:
  ros__parameters:
    foxglove:
      host: 127.0.0.1     # loopback only; another address only on purpose (--foxglove-host)
      port: 8765          # the Foxglove app's default (0: any free port)
      backlog: 1024       # messages queued per client; a slower client loses the oldest
      queue_depth: 100    # DDS keep-last depth per subscribed topic
