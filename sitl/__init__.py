"""Software-in-the-loop REMUS 100 vertical-plane vehicle that speaks ArduSub's MAVLink."""
