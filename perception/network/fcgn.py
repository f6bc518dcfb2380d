"""FCGN-style multi-grasp detector (Chu et al. 2018; paper Fig. 3) in plain torch.

backbone features (stride 16) -> grasp proposal net (3x3 conv, objectness + box regression
for 3 scales x 3 ratios per cell) -> axis-aligned NMS -> ROI align (``grid_sample`` over a
square window around each proposal, so the head sees the whole rectangle at any angle) ->
backbone head stage -> 20-way orientation classification (19 bins + "no grasp") and
class-specific box refinement -> per-class rotated NMS (``cv2.dnn.NMSBoxesRotated``).
Everything is in network-input pixels; ``GraspNet`` maps to and from original images.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from perception.network.anchors import (
    DEFAULT_RATIOS,
    DEFAULT_SCALES,
    STRIDE,
    decode,
    make_anchors,
)
from perception.network.backbones import build_backbone
from perception.network.losses import class_angle, head_loss, proposal_loss, sample_rois


@dataclass
class FCGNConfig:
    """Architecture hyper-parameters (saved with the weights)."""

    backbone: str = "small"
    input_size: int = 227
    scales: tuple[float, ...] | None = None  # default: DEFAULT_SCALES * input_size / 227
    ratios: tuple[float, ...] = DEFAULT_RATIOS
    n_bins: int = 19
    roi_size: int = 8
    roi_context: float = 1.25   # ROI window side = context * max(w, h)
    rpn_channels: int = 128
    head_pool: str = "flatten"  # "avg": global average pool (ResNet/FCGN); "flatten": + FC
    head_hidden: int = 256      # FC width after flattening
    angle_smoothing: bool = True  # score = p(bin) + p(neighbour bins), see FCGN.detect
    loss_weights: dict = field(default_factory=lambda: {"lambda": 1.0, "lambda2": 1.0})

    def __post_init__(self) -> None:
        if self.scales is None:
            self.scales = tuple(round(s * self.input_size / 227.0, 2) for s in DEFAULT_SCALES)

    @classmethod
    def from_dict(cls, d: dict) -> FCGNConfig:
        d = dict(d)
        for key in ("scales", "ratios"):
            if key in d:
                d[key] = tuple(d[key])
        return cls(**d)

    def as_dict(self) -> dict:
        return asdict(self)


_BACKBONE_DEFAULTS = {
    "small": {"input_size": 160},
    "resnet18": {"input_size": 227, "roi_size": 14, "rpn_channels": 256, "head_pool": "avg"},
    "resnet50": {"input_size": 227, "roi_size": 14, "rpn_channels": 512, "head_pool": "avg"},
}


def config_for(backbone: str, **overrides: object) -> FCGNConfig:
    """Default configuration per backbone: ResNets as FCGN (227 input, 14x14 ROI align,
    average-pooled head); ``small`` at 160 px with an 8x8 ROI and a flattened FC head."""
    if backbone not in _BACKBONE_DEFAULTS:
        raise ValueError(f"unknown backbone {backbone!r}; choose from {sorted(_BACKBONE_DEFAULTS)}")
    return FCGNConfig(backbone=backbone, **{**_BACKBONE_DEFAULTS[backbone], **overrides})


def to_tensor(images: np.ndarray) -> torch.Tensor:
    """(B, S, S, 3) uint8 -> normalised (B, 3, S, S) float tensor."""
    x = torch.from_numpy(np.ascontiguousarray(images)).permute(0, 3, 1, 2).float()
    return (x / 255.0 - 0.5) / 0.25


def nms(boxes: torch.Tensor, scores: torch.Tensor, iou: float, keep_max: int) -> torch.Tensor:
    """Axis-aligned NMS of ``(cx, cy, w, h)`` boxes (``cv2.dnn.NMSBoxes``) ranked by
    ``scores`` (any real values); kept indices, best first."""
    b = boxes.detach().numpy().astype(float)
    rects = np.column_stack([b[:, :2] - b[:, 2:] / 2, b[:, 2:]]).tolist()
    conf = torch.sigmoid(scores.detach().double()).numpy().tolist()
    idx = cv2.dnn.NMSBoxes(rects, conf, 0.0, iou,
                           top_k=keep_max)
    return torch.as_tensor(np.asarray(idx, dtype=np.int64).reshape(-1)[:keep_max])


class FCGN(nn.Module):
    """Backbone + grasp proposal net + ROI head; see the module docstring."""

    def __init__(self, cfg: FCGNConfig | None = None) -> None:
        super().__init__()
        self.cfg = cfg or FCGNConfig()
        self.backbone = build_backbone(self.cfg.backbone)
        c, a = self.backbone.feature_channels, len(self.cfg.scales) * len(self.cfg.ratios)
        self.rpn_conv = nn.Sequential(nn.Conv2d(c, self.cfg.rpn_channels, 3, padding=1),
                                      nn.ReLU(inplace=True))
        self.rpn_obj = nn.Conv2d(self.cfg.rpn_channels, a, 1)
        self.rpn_reg = nn.Conv2d(self.cfg.rpn_channels, 4 * a, 1)
        n_cls, width = self.cfg.n_bins + 1, self.backbone.head_channels
        if self.cfg.head_pool == "avg":
            self.pool = nn.Sequential(nn.AdaptiveAvgPool2d(1), nn.Flatten())
        else:  # keep the ROI's spatial layout: orientation is easy to read from it
            cells = ((self.cfg.roi_size + 1) // 2) ** 2
            self.pool = nn.Sequential(nn.Flatten(), nn.Linear(width * cells, self.cfg.head_hidden),
                                      nn.ReLU(inplace=True))
            width = self.cfg.head_hidden
        self.cls = nn.Linear(width, n_cls)
        self.reg = nn.Linear(width, 4 * n_cls)
        for layer in (self.rpn_obj, self.rpn_reg, self.cls, self.reg):
            nn.init.normal_(layer.weight, std=0.01)
            nn.init.zeros_(layer.bias)
        self._anchors: dict[tuple[int, int], torch.Tensor] = {}

    def anchors(self, h: int, w: int) -> torch.Tensor:
        if (h, w) not in self._anchors:
            self._anchors[(h, w)] = make_anchors(h, w, self.cfg.scales, self.cfg.ratios)
        return self._anchors[(h, w)]

    def propose_raw(self, x: torch.Tensor):
        """Features, objectness logits (B, K), deltas (B, K, 4) and anchors (K, 4)."""
        feats = self.backbone.features(x)
        t = self.rpn_conv(feats)
        b, _, h, w = t.shape
        logits = self.rpn_obj(t).permute(0, 2, 3, 1).reshape(b, -1)
        deltas = self.rpn_reg(t).permute(0, 2, 3, 1).reshape(b, -1, 4)
        return feats, logits, deltas, self.anchors(h, w)

    @torch.no_grad()
    def proposals(self, logits: torch.Tensor, deltas: torch.Tensor, anchors: torch.Tensor,
                  pre_nms: int, post_nms: int, iou: float = 0.7) -> list[torch.Tensor]:
        """Per image: decoded, clipped, NMS-filtered proposal boxes (N, 4), best first."""
        size = float(self.cfg.input_size)
        out = []
        for lg, dl in zip(logits, deltas, strict=True):
            top = torch.topk(lg, min(pre_nms, len(lg))).indices
            boxes = decode(dl[top], anchors[top])
            boxes[:, :2] = boxes[:, :2].clamp(0, size)
            boxes[:, 2:] = boxes[:, 2:].clamp(2.0, size)
            out.append(boxes[nms(boxes, lg[top], iou, post_nms)])
        return out

    def roi_align(self, feats: torch.Tensor, rois: list[torch.Tensor]) -> torch.Tensor:
        """(N, C, R, R) bilinear ROI features of square windows around each box."""
        r = self.cfg.roi_size
        _, c, hf, wf = feats.shape
        lin = (torch.arange(r, dtype=torch.float32) + 0.5) / r * 2 - 1
        gy, gx = torch.meshgrid(lin, lin, indexing="ij")
        out = []
        for b, boxes in enumerate(rois):
            if len(boxes) == 0:
                continue
            half = self.cfg.roi_context * boxes[:, 2:].max(dim=1).values / 2
            # input pixel p -> normalised feature coordinate p / (STRIDE/2 * size) - 1
            px = boxes[:, 0, None, None] + gx * half[:, None, None]
            py = boxes[:, 1, None, None] + gy * half[:, None, None]
            grid = torch.stack([px / (STRIDE / 2 * wf) - 1, py / (STRIDE / 2 * hf) - 1], -1)
            g = F.grid_sample(feats[b:b + 1], grid.reshape(1, -1, r, 2), align_corners=False)
            out.append(g.reshape(c, len(boxes), r, r).permute(1, 0, 2, 3))
        return torch.cat(out) if out else feats.new_zeros((0, c, r, r))

    def head(self, roi_feats: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Orientation logits (N, C) and class-specific box deltas (N, C, 4)."""
        v = self.pool(self.backbone.head(roi_feats))
        return self.cls(v), self.reg(v).reshape(len(v), -1, 4)

    def loss(self, x: torch.Tensor, gts: list[torch.Tensor],
             gen: torch.Generator | None = None) -> dict[str, torch.Tensor]:
        """Eq. (10) = eq. (8) + eq. (9), averaged over the batch, with its four terms."""
        lw = self.cfg.loss_weights
        feats, logits, deltas, anchors = self.propose_raw(x)
        props = self.proposals(logits.detach(), deltas.detach(), anchors, 600, 128)
        terms = {"gp_c": 0.0, "gp_r": 0.0, "gc_c": 0.0, "gc_r": 0.0}
        rois, classes, targets = [], [], []
        for i, gt in enumerate(gts):
            c, r = proposal_loss(logits[i], deltas[i], anchors, gt, lw["lambda"], gen=gen)
            terms["gp_c"] = terms["gp_c"] + c / len(gts)
            terms["gp_r"] = terms["gp_r"] + r / len(gts)
            roi, cls, tgt = sample_rois(props[i], gt, self.cfg.n_bins, gen=gen)
            rois.append(roi)
            classes.append(cls)
            targets.append(tgt)
        cls_logits, box_deltas = self.head(self.roi_align(feats, rois))
        terms["gc_c"], terms["gc_r"] = head_loss(cls_logits, box_deltas, torch.cat(classes),
                                                 torch.cat(targets), lw["lambda2"])
        terms["total"] = sum(terms[k] for k in ("gp_c", "gp_r", "gc_c", "gc_r"))
        return terms

    @torch.no_grad()
    def candidates(self, x: torch.Tensor, n_proposals: int = 150, top_classes: int = 3,
                   spread: float = 0.9) -> list[tuple[np.ndarray, np.ndarray]]:
        """Per image the raw candidates ``(N, 6)`` and their orientation classes (0-based).

        Each proposal yields a grasp for its ``top_classes`` most likely orientation classes,
        scored by the class probability (plus both neighbouring bins' with
        ``angle_smoothing``: the confidence of the angle within +-1.5 bins). With ``spread``
        > 0 every candidate is also offered at its proposal's own centre (score x
        ``spread``): the refinement pulls neighbouring proposals onto the same few grasps,
        the proposal grid covers the whole object.
        """
        feats, logits, deltas, anchors = self.propose_raw(x)
        props = self.proposals(logits, deltas, anchors, 1000, n_proposals)
        cls_logits, box_deltas = self.head(self.roi_align(feats, props))
        probs = torch.softmax(cls_logits, dim=1)
        results, start = [], 0
        for boxes in props:
            n = len(boxes)
            p, d = probs[start:start + n, 1:], box_deltas[start:start + n, 1:]
            start += n
            if self.cfg.angle_smoothing:  # P(angle within one bin), the bins wrap at +-90 deg
                p = p + torch.roll(p, 1, dims=1) + torch.roll(p, -1, dims=1)
            k = min(top_classes, p.shape[1])
            score, cls = torch.topk(p, k, dim=1)
            rows = torch.arange(n)[:, None].expand(n, k).reshape(-1)
            cls, score = cls.reshape(-1), score.reshape(-1)
            refined = decode(d[rows, cls], boxes[rows])
            theta = class_angle(cls + 1, self.cfg.n_bins)
            cand = torch.cat([refined, theta[:, None], score[:, None]], 1)
            classes = cls
            if spread:
                at_prop = torch.cat([boxes[rows, :2], refined[:, 2:]], 1)
                cand = torch.cat([cand, torch.cat([at_prop, theta[:, None],
                                                   spread * score[:, None]], 1)])
                classes = torch.cat([cls, cls])
            results.append((cand.numpy(), classes.numpy()))
        return results

    @torch.no_grad()
    def detect(self, x: torch.Tensor, max_grasps: int = 30, min_score: float = 0.05,
               nms_iou: float = 0.3, n_proposals: int = 150, top_classes: int = 3,
               spread: float = 0.9) -> list[np.ndarray]:
        """Per image an (N, 6) array ``(cx, cy, w, h, theta, score)``, best first: the
        ``candidates`` through ``select_grasps`` (per-class rotated NMS as in FCGN, then one
        grasp per distinct place/angle)."""
        return [select_grasps(c, k, max_grasps, min_score, nms_iou)
                for c, k in self.candidates(x, n_proposals, top_classes, spread)]


def _nms_rotated(cand: np.ndarray, iou: float) -> np.ndarray:
    """Indices kept by ``cv2.dnn.NMSBoxesRotated`` (``cand`` sorted best first)."""
    rects = [((float(c[0]), float(c[1])), (float(c[2]), float(c[3])), math.degrees(c[4]))
             for c in cand]
    idx = cv2.dnn.NMSBoxesRotated(rects, cand[:, 5].astype(float).tolist(), 0.0, iou)
    return np.sort(np.asarray(idx, dtype=int).reshape(-1))


def _distinct(cand: np.ndarray, max_grasps: int) -> np.ndarray:
    """Greedy (best first): keep a grasp unless a kept one matches it by the Cornell
    criterion (Jaccard > 0.25 and angle within 30 deg)."""
    from perception.grasp import Grasp
    from perception.metric import matches

    kept: list[Grasp] = []
    rows = []
    for i, c in enumerate(cand):
        g = Grasp(*map(float, c))
        if not any(matches(g, k) for k in kept):
            kept.append(g)
            rows.append(i)
            if len(rows) >= max_grasps:
                break
    return cand[rows]


def select_grasps(cand: np.ndarray, classes: np.ndarray, max_grasps: int, min_score: float,
                  iou: float) -> np.ndarray:
    """Score filter, rotated NMS within each orientation class (FCGN), then at most
    ``max_grasps`` mutually distinct grasps, best first."""
    if len(cand) == 0:
        return cand.reshape(0, 6)
    order = np.argsort(-cand[:, 5], kind="stable")
    cand, classes = cand[order], classes[order]
    keep_mask = cand[:, 5] >= min_score
    keep_mask[0] = True
    cand, classes = cand[keep_mask], classes[keep_mask]
    survivors = []
    for c in np.unique(classes):
        members = np.nonzero(classes == c)[0]
        survivors.extend(members[_nms_rotated(cand[members], iou)])
    cand = cand[np.sort(np.asarray(survivors, dtype=int))]
    return _distinct(cand, max_grasps)
