"""Component models: engine, electric machines, battery, transmission, chassis."""
