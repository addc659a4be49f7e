"""
Bags, with rosbags: the tools' reading, writing, playing and recording.

``open`` (the one reader), ``write`` (the one writer: complete or nothing), ``qos`` (offered
QoS), ``play`` and ``record`` (``motion_model_replay``, in ``replay``), ``offline``
(``motion_model_offline``), ``sample_bag`` (``motion_model_sample_bag``), ``errors``.
"""
