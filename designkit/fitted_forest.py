"""The fitted random forests of a surrogate as plain arrays, predicting with numpy and a numba kernel alone.

The ``"random_forest"`` families of :mod:`designkit.models` are scikit-learn forests of binary decision trees on
the standardised inputs z = (x − m)/s. Each tree sends a point left at an internal node when z[feature] ≤
threshold, z taken in single precision as scikit-learn takes it (the comparison itself in double precision),
down to a leaf that holds the tree's answer: the mean latent value of its training runs (regressor) or the
fractions of each mechanism among them (classifier). The forest's answer is the mean over its trees:

- classifier: P = Σ_t p_t / n_trees (:class:`FittedForestClassifier`);
- regressor: the latent mean Σ_t y_t / n_trees, and with σ the trees' mean and standard deviation, as
  :class:`designkit.models.EfficiencyRegressor` reads a forest's spread (:class:`FittedForestRegressor`).

The trees of a forest are kept as one set of flat node arrays (:class:`Trees`): for every node its left and right
child (−1 at a leaf), the feature and threshold it splits on and its value, and the index of each tree's root.
The descent of all (tree, point) pairs is the kernel :func:`forest_leaves` (numba, compiled once and cached on
disk: the first call in a process pays numba's start, about a second on the project's 2-core machine under load;
then about 4 ms for 200 trees, 65,000 nodes in all, at 211 points, where a descent in numpy, level by level,
took some ten times as long). The openings of a query lie on a line (one θ/φ and φ, S/r rising), and there
:func:`forest_leaves_along` descends each tree once by ranges of points, reaching the same leaves in under a
tenth of a millisecond. The sums are taken in scikit-learn's order, so the numbers are the same to the last bit
(tests/designkit/test_fitted.py compares them with the installed scikit-learn). With :mod:`designkit.fitted` and
:mod:`designkit.fitted_linear` they let the model cache (:mod:`designkit.model_cache`) hold every family.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from .common import LatentPrediction, Standardisation, checked_inputs

__all__ = ["RANDOM_FOREST", "Trees", "forest_leaves", "forest_leaves_along", "line_axis", "FittedForestClassifier",
           "FittedForestRegressor"]

RANDOM_FOREST = "random_forest"
LEAF = -1  # the child index of a leaf (scikit-learn's TREE_LEAF)


# -- kernel --------------------------------------------------------------------------------------------------------


@numba.njit(cache=True)
def forest_leaves(left, right, feature, threshold, roots, Z32):
    """(n_trees, m) index of the leaf each point of ``Z32`` (m, d) float32 reaches in each tree: from the tree's
    root, left while Z32[i, feature] <= threshold (float32 against float64, compared in float64), else right."""
    n_trees, m = roots.shape[0], Z32.shape[0]
    out = np.empty((n_trees, m), dtype=np.int64)
    for t in range(n_trees):
        for i in range(m):
            node = roots[t]
            while left[node] != LEAF:
                if Z32[i, feature[node]] <= threshold[node]:
                    node = left[node]
                else:
                    node = right[node]
            out[t, i] = node
    return out


@numba.njit(cache=True)
def forest_leaves_along(left, right, feature, threshold, roots, Z32, k, stack_size):
    """:func:`forest_leaves` for points on a line along input ``k``: rows of ``Z32`` (m, d) float32 equal but in
    column k, non-decreasing there (the openings of one query). Each tree is descended once by ranges of rows:
    a split on input k parts the range where the rows pass its threshold (a binary search, the same comparison
    as a point's), a split on another input sends the whole range one way. ``stack_size``: at least the most
    nodes of a tree (the pending ranges are at most one a level of the path being descended, plus one, and a
    path, its children after their parent, holds no more nodes than its tree)."""
    n_trees, m = roots.shape[0], Z32.shape[0]
    out = np.empty((n_trees, m), dtype=np.int64)
    if m == 0:
        return out
    stack = np.empty((stack_size, 3), dtype=np.int64)  # pending (node, first row, row past the last)
    for t in range(n_trees):
        stack[0, 0], stack[0, 1], stack[0, 2] = roots[t], 0, m
        top = 1
        while top > 0:
            top -= 1
            node, lo, hi = stack[top, 0], stack[top, 1], stack[top, 2]
            if left[node] == LEAF:
                out[t, lo:hi] = node
                continue
            f = feature[node]
            if f == k:
                a, b = lo, hi  # first row of [lo, hi) above the threshold
                while a < b:
                    mid = (a + b) // 2
                    if Z32[mid, k] <= threshold[node]:
                        a = mid + 1
                    else:
                        b = mid
                if a > lo:
                    stack[top, 0], stack[top, 1], stack[top, 2] = left[node], lo, a
                    top += 1
                if hi > a:
                    stack[top, 0], stack[top, 1], stack[top, 2] = right[node], a, hi
                    top += 1
            else:
                stack[top, 0] = left[node] if Z32[lo, f] <= threshold[node] else right[node]
                stack[top, 1], stack[top, 2] = lo, hi
                top += 1
    return out


def line_axis(Z32: np.ndarray) -> int | None:
    """The input along which the rows of ``Z32`` (m, d) lie on a line, non-decreasing (the one column that varies,
    or 0 when none does, as for a single point), else None (and for no rows)."""
    if Z32.shape[0] == 0:
        return None
    varies = np.flatnonzero((Z32 != Z32[0]).any(axis=0))
    if len(varies) > 1:
        return None
    k = int(varies[0]) if len(varies) else 0
    return k if bool(np.all(Z32[1:, k] >= Z32[:-1, k])) else None


# -- orchestration -------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Trees:
    """A forest's trees as flat node arrays: ``left``, ``right`` (nodes,) int64, the children of each node (−1 at a
    leaf), ``feature`` (nodes,) int64 and ``threshold`` (nodes,) float64, the split of each internal node (a leaf's
    are scikit-learn's placeholders), ``value`` (nodes,) or (nodes, c) float64, the answer of each node, and
    ``roots`` (n_trees,) int64, the first node of each tree (a tree's nodes are consecutive, its root first)."""

    left: np.ndarray
    right: np.ndarray
    feature: np.ndarray
    threshold: np.ndarray
    value: np.ndarray
    roots: np.ndarray

    @classmethod
    def from_forest(cls, forest, classes: int | None = None) -> "Trees":
        """From a fitted scikit-learn forest: the regressor's value of each node, or the classifier's fractions of
        its first ``classes`` classes."""
        parts = {name: [] for name in ("left", "right", "feature", "threshold", "value")}
        roots, offset = [], 0
        for estimator in forest.estimators_:
            tree = estimator.tree_
            roots.append(offset)
            internal = tree.children_left != LEAF
            parts["left"].append(np.where(internal, tree.children_left + offset, LEAF))
            parts["right"].append(np.where(internal, tree.children_right + offset, LEAF))
            parts["feature"].append(tree.feature)
            parts["threshold"].append(tree.threshold)
            parts["value"].append(tree.value[:, 0, 0] if classes is None else tree.value[:, 0, :classes])
            offset += tree.node_count
        kinds = {"left": np.int64, "right": np.int64, "feature": np.int64, "threshold": np.float64,
                 "value": np.float64}
        return cls(**{name: np.ascontiguousarray(np.concatenate(parts[name]), dtype=kinds[name]) for name in parts},
                   roots=np.asarray(roots, dtype=np.int64))

    @property
    def n_trees(self) -> int:
        return len(self.roots)

    @property
    def most_nodes(self) -> int:
        """The most nodes of a tree."""
        return int(np.diff(np.append(self.roots, len(self.left))).max())

    def values(self, Z: np.ndarray) -> np.ndarray:
        """Each tree's value at each row of the standardised inputs Z (m, d): (n_trees, m) or (n_trees, m, c); the
        leaves from :func:`forest_leaves_along` when the rows lie on a line (:func:`line_axis`), else from
        :func:`forest_leaves`. ValueError for an input too large for single precision (as scikit-learn)."""
        with np.errstate(over="ignore"):
            Z32 = np.ascontiguousarray(Z, dtype=np.float32)
        if not np.isfinite(Z32).all():
            raise ValueError("X holds a value too large for single precision, as the trees compare it")
        k = line_axis(Z32)
        if k is None:
            leaves = forest_leaves(self.left, self.right, self.feature, self.threshold, self.roots, Z32)
        else:
            leaves = forest_leaves_along(self.left, self.right, self.feature, self.threshold, self.roots, Z32, k,
                                         self.most_nodes)
        return self.value[leaves]


class FittedForestClassifier:
    """The random-forest mechanism classifier, fitted: probabilities of the mechanisms over (θ/φ, S/r, φ).

    classes_ (array of str): the mechanisms seen in the fit, sorted; scaler_
    (:class:`designkit.common.Standardisation`); trees (:class:`Trees`, values (nodes, classes)): None for a
    single class (then predicted with probability one).
    """

    family = RANDOM_FOREST

    def __init__(self, classes, scaler: Standardisation, trees: Trees | None):
        self.classes_ = np.asarray(classes)
        self.scaler_ = scaler
        self.trees = trees
        self.n_features_in_ = len(scaler.mean_)

    @classmethod
    def from_estimator(cls, estimator) -> "FittedForestClassifier":
        """From a fitted :class:`designkit.models.MechanismClassifier` of the random-forest family."""
        scaler = Standardisation.from_scaler(estimator.scaler_)
        if estimator.model_ is None:
            return cls(estimator.classes_, scaler, None)
        return cls(estimator.classes_, scaler, Trees.from_forest(estimator.model_, len(estimator.classes_)))

    def predict_proba(self, X) -> np.ndarray:
        """(n, n_classes) probabilities, columns in the order of ``classes_``: the trees' fractions summed tree by
        tree, then divided by their number."""
        X = checked_inputs(X, self.n_features_in_)
        if self.trees is None:
            return np.ones((X.shape[0], 1))
        per_tree = self.trees.values(self.scaler_.transform(X))
        proba = np.zeros((X.shape[0], len(self.classes_)))
        for p in per_tree:
            proba += p
        proba /= self.trees.n_trees
        return proba

    def predict(self, X) -> np.ndarray:
        """The most probable mechanism of each row."""
        return self.classes_[np.argmax(self.predict_proba(X), axis=1)]


class FittedForestRegressor(LatentPrediction):
    """The random-forest efficiency regressor, fitted (see :class:`designkit.models.EfficiencyRegressor`).

    link (str): "identity" or "logit"; scaler_ (:class:`designkit.common.Standardisation`); trees
    (:class:`Trees`, values (nodes,): the latent mean of each node's training runs).
    """

    family = RANDOM_FOREST

    def __init__(self, link: str, scaler: Standardisation, trees: Trees):
        self.link, self.scaler_, self.trees = link, scaler, trees
        self.n_features_in_ = len(scaler.mean_)

    @classmethod
    def from_estimator(cls, estimator) -> "FittedForestRegressor":
        """From a fitted :class:`designkit.models.EfficiencyRegressor` of the random-forest family."""
        scaler = Standardisation.from_scaler(estimator.scaler_)
        return cls(estimator.link, scaler, Trees.from_forest(estimator.model_))

    def predict_latent(self, X, return_std: bool = True):
        """Latent (link-space) mean and standard deviation over the trees (std None unless ``return_std``)."""
        X = checked_inputs(X, self.n_features_in_)
        per_tree = self.trees.values(self.scaler_.transform(X))
        if return_std:
            return per_tree.mean(axis=0), per_tree.std(axis=0)
        mean = np.zeros(X.shape[0])
        for y in per_tree:
            mean += y
        mean /= self.trees.n_trees
        return mean, None
