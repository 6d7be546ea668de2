"""The wire contract of the bench: topics, message types, CDR codecs and run metadata (no rclpy).

Submodules load on first use: the topic names must not pull numpy (the codecs' arrays) into the CLI
before it has started its fork server.
"""

from surge_sil._lazy import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "codecs": (
            "FIXED_LAYOUTS",
            "MAX_STAMP_NS",
            "NS_PER_S",
            "StampedCodec",
            "cdr_frame_id",
            "cdr_stamp_ns",
            "decode_clock",
            "decode_fixed",
            "encode_clock",
        ),
        "metadata": ("METADATA_PREFIX", "RunMetadata"),
        "topics": (
            "CLOCK",
            "CONTROLLER_INPUTS",
            "DEFAULT_FIELDS",
            "FLOAT64",
            "FRAME_ID",
            "HEADER",
            "ODOMETRY",
            "TIME",
            "TOPIC_CLOCK",
            "TOPIC_DISTURBANCE",
            "TOPIC_LOCKSTEP_TICKS",
            "TOPIC_MEASURED_SPEED",
            "TOPIC_REFERENCE",
            "TOPIC_THRUST_CMD",
            "TOPIC_TRUE_SPEED",
            "TOPIC_TYPES",
            "TOPIC_WRITER_STALLS",
            "TOPICS",
            "TWIST_STAMPED",
            "WRENCH_STAMPED",
            "Topic",
            "message_module",
            "readers_of",
        ),
    },
)
