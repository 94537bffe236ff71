"""Writing recordings in other tools' formats."""
