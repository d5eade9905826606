"""Device emulators that speak the real wire protocols, driven by one plant on a virtual clock."""
