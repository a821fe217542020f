"""``python -m idto_study``: the ``idto-study`` command."""
import sys

from idto_study.entry import main

sys.exit(main())
