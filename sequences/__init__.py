"""Campaign files and the sequencer that turns a campaign into steps the engine runs."""
