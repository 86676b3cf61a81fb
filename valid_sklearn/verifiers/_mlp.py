"""The VaLID verifier: a small MLP, trained with skorch, behind a scikit-learn classifier."""

from __future__ import annotations

from numbers import Integral, Real

import numpy as np
from sklearn.base import BaseEstimator, ClassifierMixin

from .._defaults import (
    DEFAULT_ADMISSION,
    DEFAULT_B,
    DEFAULT_FUSION,
    DEFAULT_GAMMA,
    DEFAULT_METRICS,
    DEFAULT_REJECTED,
    PAPER_RECIPE,
)
from .._sklearn_compat import StrOptions, _fit_context
from .._threads import native_threads
from ._constraints import Number
from ._mlp_files import MLPFiles
from ._mlp_training import MLPTraining
from ._nn import (
    PREDICT_BLOCK,
    _Net,
    torch_threads,
)
from ._operating_point import OperatingPointMixin
from ._tabular import feature_bins

__all__ = ["PAPER_RECIPE", "VaLIDVerifier"]


class VaLIDVerifier(MLPFiles, MLPTraining, OperatingPointMixin, ClassifierMixin, BaseEstimator):
    """Says whether a LiDAR box is real, from its VaLID feature vector.

    A 3-layer ReLU MLP that outputs a logit, trained by skorch's
    :class:`~skorch.NeuralNetBinaryClassifier` with binary cross-entropy in which the
    positive class weighs ``pos_weight`` (the paper's class weight 1:10) and Adam. Inputs
    are standardised inside the estimator, so raw LiDAR scores (Point-GNN's run from 0.25 to
    187) and normalised box coordinates train together.

    The defaults train to convergence whatever the data size: Adam at ``1e-3`` for up to
    ``max_epochs`` epochs, stopped by skorch's :class:`~skorch.callbacks.EarlyStopping` when
    the loss on held-out *frames* has not improved for ``n_iter_no_change`` epochs, with the
    best epoch's weights restored. The paper's fixed recipe is :data:`PAPER_RECIPE`
    (``VaLIDVerifier(**PAPER_RECIPE)``: Adam ``1e-4``, 50 epochs, batch 64, threshold 0.5).

    Parameters
    ----------
    hidden_sizes : tuple of int, default=(64, 32)
        Widths of the two hidden layers.
    lr : float, default=1e-3
        Adam learning rate (the paper: 1e-4).
    max_epochs : int, default=200
        Epochs at most (the paper: 50, without early stopping).
    batch_size : int, default=256
    pos_weight : float, default=10.0
        Weight of positives in the loss relative to negatives.
    early_stopping : 'auto' or bool, default='auto'
        Hold out ``validation_fraction`` of the frames (``groups``) and stop when their loss
        stops improving; the best epoch's weights are kept. ``'auto'``: on from 1000 rows
        (below that, ``max_epochs`` full epochs, as scikit-learn's gradient boosting does).
    validation_fraction : float, default=0.15
        Share of the groups held out for early stopping.
    n_iter_no_change : int, default=10
        Patience of the early stopping, in epochs.
    threshold : float, default=0.5
        ``predict`` says "real" when ``p >= threshold``; rescoring rejects the rest. Used as
        it is when ``max_tp_loss`` is None.
    max_tp_loss : float or None, default=None
        Operating point by true-positive loss: the threshold is chosen from out-of-fold
        predictions (``cv`` folds over ``groups``) as the largest that rejects at most this
        share of the real boxes, per class when ``classes`` are given to ``fit``.
    cv : int, cross-validation generator or iterable, default=3
        The out-of-fold predictions that pick the threshold: an int is that many
        :class:`~sklearn.model_selection.GroupKFold` folds over ``groups``; a splitter or a
        list of ``(train, test)`` index pairs is used as it is.
    fusion : {'blend', 'power', 'product', 'lidar'}, default='blend'
        The final score of a box (:mod:`valid_sklearn.fusion`): ``score**(1 - b) * p**b``,
        ``score * p**gamma``, the paper's ``score * p``, or the LiDAR score unchanged.
    gamma : float or 'auto', default=0.1
        The exponent of ``'power'``, and the final score ``score * p**gamma`` of
        ``b='auto'`` without ground truth. 0.1 is the largest that lowered no difficulty of
        any shared pair, class and frame split with this MLP (``benchmarks/README.md``);
        ``'auto'`` picks one per class on the out-of-fold predictions by a label-level AP
        (:func:`~valid_sklearn.fusion.choose_gamma`; measured, it picks about 1, the
        product, and costs TED-S Easy AP).
    b : float in [0, 1] or 'auto', default='auto'
        The weight of ``p`` in ``'blend'``: 0 ranks by the LiDAR score, 0.5 as the paper's
        product, 1 by ``p`` alone. ``'auto'`` chooses it per class when ``fit`` is given
        the detection table (``detections``) and this estimator its ``ground_truth``: the
        out-of-fold probabilities rescore the training frames with every ``b`` of
        :data:`~valid_sklearn.fusion.BLEND_GRID`, KITTI AP (``metric`` and ``metrics``)
        scores each against those frames' own labels, and
        :func:`~valid_sklearn.fusion.race_choice` takes the best mean ``metric`` gain over
        Easy / Moderate / Hard, discounted by its bootstrap standard errors, among the
        candidates that lower no guarded metric and difficulty. Without ground
        truth the final score is ``score * p**gamma`` (with a
        :class:`~valid_sklearn.tables.ValidSklearnWarning` when a pipeline fits it).
    ground_truth : DataFrame or None, default=None
        KITTI labels (a box table) of the training frames, for ``b='auto'``; each ``fit``
        uses the labels of the frames its detections are on, so the folds of a search stay
        apart. Not kept in model files.
    metric : {'3d', 'bev', '2d', 'aos'}, default='3d'
        The KITTI AP that chooses ``b`` (AP R40): the race's objective.
    metrics : tuple of str or None, default=('2d', 'bev', '3d', 'aos')
        The KITTI APs a candidate may not harm at any difficulty (``admission``): every
        metric ``evaluate`` prints. Where every candidate harms one of them for a class,
        that class keeps the LiDAR ranking and nothing of it is demoted. ``None`` or
        ``('3d',)``: ``metric`` alone, as before 0.5.
    admission : {'harm', 'strict'}, default='harm'
        What counts as harm (:func:`~valid_sklearn.fusion.race_choice`): ``'harm'``, a
        loss larger than :data:`~valid_sklearn.fusion.HARM_FLOOR` points or than
        :data:`~valid_sklearn.fusion.HARM_SHARE` of the candidate's gain on ``metric``,
        or one the frames show beyond that share; ``'strict'`` (0.5.0), any cell whose
        gain less :data:`~valid_sklearn.fusion.RACE_SIGMAS` standard errors is below
        ``-``:data:`~valid_sklearn.fusion.RACE_TOLERANCE`.
    rejected : {'demote', 'drop', 'keep'}, default='demote'
        Rejected boxes are kept below every accepted box (their true positives still count
        at the recall tail), dropped (the paper), or kept with their fused score.
    quantiles : int or None, default=None
        Map every feature through its training quantiles (this many) to [0, 1] before
        standardising, as a tree ensemble's binning sees it: a matched IoU of 0.51 and the
        "no camera box" 0 are far apart whatever the feature's scale.
    standardize : bool, default=True
        Centre and scale every feature with the (weighted) training mean and deviation.
    embedding : {None, 'piecewise', 'periodic'}, default=None
        Embed every (scaled) feature in 16 numbers before the network (Gorishniy et al.,
        2022): piecewise-linear over 32 training-quantile bins, or periodic. Needs the
        ``tabular`` extra (``rtdl-num-embeddings``).
    ensemble_size : int or None, default=None
        Train TabM's parameter-efficient ensemble of this many networks (shared weights,
        per-member scalings; Gorishniy et al., 2025) and predict their mean probability;
        its blocks are ``len(hidden_sizes)`` layers of ``max(hidden_sizes)`` units. Needs
        the ``tabular`` extra (``tabm``). Neither option closed the gap to the trees
        (``benchmarks/README.md``).
    random_state : int, RandomState instance or None, default=None
        Seeds weight initialisation, batch order and the held-out split: the same seed gives
        the same probabilities on the CPU.
    device : str, default='cpu'
        Torch device of the network.
    n_threads : int or None, default=1
        Torch intra-op threads, and OpenMP and BLAS threads, during ``fit`` and
        ``predict_proba`` (the caller's settings are restored afterwards); ``None`` leaves
        them alone. Run fits in parallel
        with joblib (``n_jobs``) instead.
    verbose : int, default=0
        1 shows skorch's epoch table.

    Attributes
    ----------
    classes_ : ndarray of shape (2,)
    net_ : skorch.NeuralNetBinaryClassifier
        The trained network; ``net_.history`` holds the losses per epoch.
    n_epochs_ : int
        Epochs trained (fewer than ``max_epochs`` when early stopping stopped the training).
    best_epoch_ : int
        The epoch whose weights were kept (the last one without early stopping).
    threshold_ : float
        The threshold in use: ``threshold``, or the one chosen for ``max_tp_loss`` (the
        smallest class threshold when there are several, so that ``predict`` without classes
        keeps every class's target).
    fusion_ : str
        The final-score rule in use: ``fusion``, or ``'power'`` where ``b='auto'`` had no
        ground truth.
    fusion_b_ : dict of str to float
        The ``'blend'`` weight per class (``''``: any other class, e.g. one KITTI does not
        evaluate).
    fusion_gamma_ : dict of str to float
        The ``'power'`` exponent per class (``''``: every class).
    fusion_race_ : DataFrame
        With ``b='auto'`` and ground truth: the out-of-fold KITTI AP of every candidate
        (:func:`~valid_sklearn.fusion.race_blends`) on every metric raced, with the
        ``threshold`` each class raced with and the image model's ``weight_2d`` and
        ``floor_2d``.
    class_thresholds_ : dict of str to float
        Threshold per class when ``max_tp_loss`` was set and ``classes`` were given; 0 for
        a class the race left to the LiDAR ranking (no candidate gained without harm).
    oof_proba_ : ndarray of shape (n_samples,)
        Out-of-fold probabilities that chose the threshold (only with ``max_tp_loss``).
    mean_ : ndarray of shape (n_features,)
        Feature means removed before the network.
    scale_ : ndarray of shape (n_features,)
        Feature deviations divided out before the network.
    quantiles_ : ndarray of shape (quantiles, n_features) or None
        The training quantiles of every feature (with ``quantiles``).
    bins_ : ndarray of shape (n_features, n_edges) or None
        The piecewise-linear embedding's bin edges per feature (with
        ``embedding='piecewise'``; a row's last edge repeats to fill it).
    n_features_in_ : int
    feature_names_in_ : ndarray of str
        Only when ``X`` had string column names.

    See Also
    --------
    FeatureBuilder : Makes the feature vectors.
    rescore_detections : Applies the fitted verifier to a detection table.

    Notes
    -----
    Held-out data is always split by ``groups`` (the frame of every row;
    :func:`~valid_sklearn.make_valid_pipeline` passes them), never by row: boxes
    of one frame share a camera image. Without ``groups`` the rows are cut into 20
    contiguous blocks, which keeps the frames of a frame-sorted table together except at the
    block edges. A progress bar over epochs shows on a terminal;
    ``VALID_SKLEARN_PROGRESS=0`` silences it (``1`` forces it).

    Examples
    --------
    >>> import numpy as np
    >>> from valid_sklearn import VaLIDVerifier
    >>> rng = np.random.RandomState(0)
    >>> X = rng.normal(size=(400, 3))
    >>> y = (X[:, 0] + 0.3 * rng.normal(size=400) > 0).astype(int)
    >>> clf = VaLIDVerifier(pos_weight=1.0, early_stopping=True, random_state=0).fit(X, y)
    >>> clf.score(X, y) > 0.9, clf.n_epochs_ < clf.max_epochs
    (True, True)
    >>> clf.predict_proba(X[:2]).shape
    (2, 2)
    >>> tuned = VaLIDVerifier(max_tp_loss=0.02, random_state=0).fit(X, y)
    >>> bool(tuned.threshold_ < 0.5)
    True
    """

    _parameter_constraints: dict = {
        "hidden_sizes": [tuple, list],
        "lr": [Number(Real, 0, None, closed="neither")],
        "max_epochs": [Number(Integral, 1, None, closed="left")],
        "batch_size": [Number(Integral, 1, None, closed="left")],
        "pos_weight": [Number(Real, 0, None, closed="neither")],
        "early_stopping": [StrOptions({"auto"}), "boolean"],
        "validation_fraction": [Number(Real, 0, 1, closed="neither")],
        "n_iter_no_change": [Number(Integral, 1, None, closed="left")],
        **OperatingPointMixin._operating_point_constraints,
        "quantiles": [Number(Integral, 2, 10_000, closed="both"), None],
        "standardize": ["boolean"],
        "embedding": [StrOptions({"piecewise", "periodic"}), None],
        "ensemble_size": [Number(Integral, 1, 256, closed="both"), None],
        "random_state": ["random_state"],
        "device": [StrOptions({"cpu", "cuda", "mps"}), str],
        "n_threads": [Number(Integral, 1, None, closed="left"), None],
        "verbose": ["verbose"],
    }

    def __init__(
        self,
        hidden_sizes=(64, 32),
        lr=1e-3,
        max_epochs=200,
        batch_size=256,
        pos_weight=10.0,
        early_stopping="auto",
        validation_fraction=0.15,
        n_iter_no_change=10,
        threshold=0.5,
        max_tp_loss=None,
        cv=3,
        fusion=DEFAULT_FUSION,
        gamma=DEFAULT_GAMMA["mlp"],
        b=DEFAULT_B,
        rejected=DEFAULT_REJECTED,
        ground_truth=None,
        metric="3d",
        metrics=DEFAULT_METRICS,
        admission=DEFAULT_ADMISSION,
        quantiles=None,
        standardize=True,
        embedding=None,
        ensemble_size=None,
        random_state=None,
        device="cpu",
        n_threads=1,
        verbose=0,
    ):
        self.hidden_sizes = hidden_sizes
        self.lr = lr
        self.max_epochs = max_epochs
        self.batch_size = batch_size
        self.pos_weight = pos_weight
        self.early_stopping = early_stopping
        self.validation_fraction = validation_fraction
        self.n_iter_no_change = n_iter_no_change
        self.threshold = threshold
        self.max_tp_loss = max_tp_loss
        self.cv = cv
        self.fusion = fusion
        self.gamma = gamma
        self.b = b
        self.rejected = rejected
        self.ground_truth = ground_truth
        self.metric = metric
        self.metrics = metrics
        self.admission = admission
        self.quantiles = quantiles
        self.standardize = standardize
        self.embedding = embedding
        self.ensemble_size = ensemble_size
        self.random_state = random_state
        self.device = device
        self.n_threads = n_threads
        self.verbose = verbose

    def _check_hidden_sizes(self) -> tuple[int, ...]:
        sizes = tuple(self.hidden_sizes)
        if not sizes or not all(isinstance(h, Integral) and h >= 1 for h in sizes):
            raise ValueError(
                "The 'hidden_sizes' parameter of VaLIDVerifier must be a non-empty tuple of "
                f"positive integers. Got {self.hidden_sizes!r} instead."
            )
        return tuple(int(h) for h in sizes)

    def _tabular(self) -> bool:
        """Whether the network is the tabular options' module rather than the paper's."""
        return self.embedding is not None or self.ensemble_size is not None

    def _fit_one(self, rows, seed: int) -> _Net:
        return self._train(rows, seed)[0]

    @_fit_context(prefer_skip_nested_validation=True)
    def fit(
        self,
        X,
        y,
        sample_weight=None,
        groups=None,
        classes=None,
        scores=None,
        heights=None,
        detections=None,
    ):
        """Train the network (and pick the operating point when ``max_tp_loss`` is set).

        Parameters
        ----------
        X : array-like of shape (n_samples, n_features)
            Feature vectors (from :class:`FeatureBuilder`).
        y : array-like of shape (n_samples,)
            Two classes; the larger label (e.g. 1) is the "real box" class.
        sample_weight : array-like of shape (n_samples,), default=None
            Per-row loss weights, e.g. 0 for boxes the evaluation ignores anyway.
        groups : array-like of shape (n_samples,), default=None
            The frame of every row: held-out rows for early stopping and for the threshold
            are whole groups.
        classes : array-like of shape (n_samples,), default=None
            The object class of every row, for one threshold (and one fusion exponent) per
            class.
        scores : array-like of shape (n_samples,), default=None
            The LiDAR score of every row, for ``gamma='auto'``.
        heights : array-like of shape (n_samples,), default=None
            The 2D box height of every row in pixels (Easy-sized boxes must not lose rank
            when ``gamma`` is chosen).
        detections : DataFrame of shape (n_samples, ...), default=None
            The detection table behind ``X`` (row for row), for ``b='auto'``: its frames'
            ground truth scores every candidate final score. ``VaLIDPipeline`` passes it.

        Returns
        -------
        self : VaLIDVerifier
        """
        rows, seed = self._fit_inputs(X, y, sample_weight, groups, classes, scores, heights)
        X, sw = rows.X, rows.sw
        self._check_hidden_sizes()
        self.quantiles_ = (
            None
            if self.quantiles is None
            else np.quantile(X, np.linspace(0, 1, int(self.quantiles)), axis=0)
        )
        if self.standardize:
            R = self._ranked(X)
            self.mean_ = np.average(R, axis=0, weights=sw)
            scale = np.sqrt(np.average((R - self.mean_) ** 2, axis=0, weights=sw))
            self.scale_ = np.where(scale > 0, scale, 1.0)
        else:
            self.mean_, self.scale_ = np.zeros(X.shape[1]), np.ones(X.shape[1])
        self.bins_ = (
            feature_bins(self._scaled(X).numpy()) if self.embedding == "piecewise" else None
        )
        with torch_threads(self.n_threads), native_threads(self.n_threads):
            self.net_, self.n_epochs_, self.best_epoch_ = self._train(rows, seed)
            self._fit_operating_point(rows, seed, detections)
        return self

    def _predict_p(self, X: np.ndarray) -> np.ndarray:
        if len(X) <= PREDICT_BLOCK:  # one block: torch's own thread count is all it uses
            with torch_threads(self.n_threads):
                return self._proba(self.net_, X)
        with torch_threads(self.n_threads), native_threads(self.n_threads):
            return self._proba(self.net_, X)

    def __sklearn_tags__(self):
        tags = super().__sklearn_tags__()
        tags.classifier_tags.multi_class = False
        tags.non_deterministic = self.device != "cpu"
        return tags
