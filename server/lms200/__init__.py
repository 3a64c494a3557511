"""The SICK LMS200 on a serial line: driver, laser source, emulator and command-line tools."""
