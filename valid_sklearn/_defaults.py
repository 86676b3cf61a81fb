"""The method's recipes as named constants, free of torch and scikit-learn imports."""

#: The paper's fixed recipe (Adam 1e-4, 50 epochs, no early stopping, threshold 0.5,
#: final score ``score * p``, rejected boxes dropped): ``VaLIDVerifier(**PAPER_RECIPE)``
#: reproduces it.
PAPER_RECIPE: dict = {
    "lr": 1e-4,
    "max_epochs": 50,
    "batch_size": 64,
    "early_stopping": False,
    "max_tp_loss": None,
    "threshold": 0.5,
    "fusion": "product",
    "rejected": "drop",
}

#: The operating point a VaLID pipeline gets by default: reject at most this share of the
#: real boxes of each class, chosen from out-of-fold predictions on whole frames. Measured
#: on every shared LiDAR x camera pair and class over three frame splits
#: (``benchmarks/measure_defaults.py``): larger targets remove more false positives but cost
#: Car AP R40 at the recall tail.
DEFAULT_MAX_TP_LOSS = 0.0025

#: The verifier a VaLID pipeline gets by default: the tree ensemble (``HGBVerifier``), ahead
#: of the paper's MLP on every shared LiDAR x camera pair, class and difficulty, whatever
#: the fusion rule, and faster to fit (``benchmarks/measure_fusion.py``). The MLP
#: (``VaLIDVerifier``) is ``verifier='mlp'``.
DEFAULT_VERIFIER = "hgb"

#: The final score: ``score**(1 - b) * p**b`` with ``b`` chosen per class at fit time by
#: KITTI AP on out-of-fold frames against their own ground truth (``b='auto'``), rejected
#: boxes kept below every accepted one (dropping them costs Hard its last recall points).
#: No fixed rule wins everywhere: the verifier's ``p`` ranks PointRCNN's and Point-GNN's
#: boxes better than any product, while on TED-S it lowers Easy AP.
DEFAULT_FUSION = "blend"
DEFAULT_B = "auto"
DEFAULT_REJECTED = "demote"
#: The KITTI metrics the final score's race may not lower (``metrics``), 3D AP being the
#: objective (``metric``): every metric ``evaluate`` prints. Guarding 2D and orientation AP
#: trains the tree verifier an image model too (is the box right in the image?), whose
#: probability the race may weigh in (``benchmarks/measure_final_score.py``).
DEFAULT_METRICS = ("2d", "bev", "3d", "aos")
#: How the race weighs a guarded metric's loss against the objective's gain
#: (:func:`~valid_sklearn.fusion.race_choice`): ``'harm'`` refuses a loss that matters next
#: to the 3D gain; ``'strict'`` (0.5.0) refuses a rule unless every metric's gain is shown.
DEFAULT_ADMISSION = "harm"
#: The LiDAR-side features of FeatureBuilder (range, 3D size, yaw, crowding) are on in the
#: pipeline: with the final score chosen by KITTI AP they lifted every shared pair's mean
#: Moderate gain and lowered none beyond noise at any difficulty
#: (``benchmarks/measure_final_score.py``; the figures in ``benchmarks/README.md``).
#: FeatureBuilder alone keeps the paper's feature vector.
DEFAULT_LIDAR_3D = True

#: Without ground truth at fit time the final score falls back to ``score * p**gamma``:
#: the largest exponents that lowered no difficulty of any shared pair and class on any of
#: three frame splits, per verifier (``benchmarks/measure_fusion.py``).
DEFAULT_GAMMA = {"mlp": 0.1, "hgb": 0.25}
