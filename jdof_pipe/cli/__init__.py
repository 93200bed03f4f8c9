"""The ``jdof-pipe`` command line (click)."""
