"""``python -m clsafe`` is ``python -m clsafe.book``."""
import sys

from clsafe.book import main

sys.exit(main())
