"""Background jobs for the UI: an ``fpc`` command in a worker Python (``runner``), the one
registry and timer that follow every running job (``registry``), and the operator mixin
and Cancel operator (``job_operator``)."""
