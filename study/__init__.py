"""The study floor: the packaged study files and their readers (``*_file.py``), the
library API (``api.py``) and the command line on top of it (``cli.py``)."""
