"""Pure control math: identifier, sliding surface, sliding-mode law, reference governor,
baselines. No I/O, no clock, no asyncio, no pymavlink: (state, measurement, dt) -> command."""
