"""The world model: map files -> building footprints -> a safe occupancy grid."""
