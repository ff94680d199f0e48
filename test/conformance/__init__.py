"""Bridge conformance suite (docs/BRIDGE_CONTRACT.md) and the shared test harness."""
