"""The Morduc robot server: every Morduc service over aiohttp, sensors behind swappable sources."""
