"""Bad-input corpus of the reliability tests: functions that write bad files into a folder (``corpus.py``)."""
