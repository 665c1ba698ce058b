"""Generated protobuf modules; import them through jaiabot_sensors.messages."""
