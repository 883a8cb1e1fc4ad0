"""Generated protobuf messages of package pickbus.v1 (do not edit; `make proto`)."""
