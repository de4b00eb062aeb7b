"""Everything that touches a wire, or stands in for one: ARCOS and laser protocols, links, the emulator."""
