"""``python -m agents.sweep``."""

from agents.sweep.cli import main

if __name__ == "__main__":
    main()
