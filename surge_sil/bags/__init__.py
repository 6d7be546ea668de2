"""rosbag2 MCAP bags: writing (``writer``), message schemas (``schemas``) and reading (``reader``)."""
