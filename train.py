"""Thin entry point: see glamr.train."""
from glamr.train import main

if __name__ == "__main__":
    main()
