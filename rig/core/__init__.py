"""The core every layer may import: configuration, errors, records, the sink interface and event kinds."""
