"""Vehicle links: one `VehicleLink` protocol, a pymavlink and a MAVSDK implementation."""
