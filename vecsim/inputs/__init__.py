"""What a user gives and how it is read: limits, files, flags, the manifest (bodies, their mass
properties, actuators), the action layout, scenarios and sequences."""
