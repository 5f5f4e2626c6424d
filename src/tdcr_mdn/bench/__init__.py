"""The benchmarks of every stage (``tdcr-bench <target>``)."""
