"""Background jobs for the UI: an ``fpc`` command in a worker Python (``runner``) and the
modal-operator plumbing that shows its progress and cancels it (``modal``)."""
