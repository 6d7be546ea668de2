"""rosbag2 bags: an MCAP writer, a fast reader and their errors (submodules load on first use)."""

from surge_sil._lazy import lazy_face

__all__, __getattr__, __dir__ = lazy_face(
    __name__,
    {
        "errors": (
            "BagError",
            "BagExistsError",
            "BagWriteError",
            "EmptyBagError",
            "MissingTopicError",
            "NotABagError",
            "UnknownMessageTypeError",
        ),
        "reader": (
            "MCAP_MAGIC",
            "Bag",
            "Series",
            "TopicInfo",
            "TruncatedBagWarning",
            "Truncation",
            "open_bag",
        ),
        "schemas": ("is_stamped", "message_definition", "typestore"),
        "writer": ("DEFAULT_CHUNK_MESSAGES", "DEFAULT_CHUNK_PERIOD_S", "BagWriter"),
    },
)
