"""A training run draws its curves: curves.png beside metrics.csv, with the validation panel when
the run validated, each line the CSV's own column."""

import csv

import cv2
import pytest

from training.config import DataConfig, DatasetSpec, LossConfig, OptimConfig, TrainConfig, ValidationConfig
from training.plots import read_csv_rows, training_curves_figure, training_curves_plot
from training.trainer import Trainer


def tiny(out, every: int) -> TrainConfig:
    return TrainConfig(
        model="statrack_tiny",
        data=DataConfig(datasets=(DatasetSpec("synthetic", count=20, first_seed=700, frames=20),), max_gap=8,
                        samples_per_epoch=16),
        loss=LossConfig(mi="adaptive", mi_warmup_steps=2),
        optim=OptimConfig(batch_size=4, lr=1e-3, epochs=1, lr_drop_epoch=1, grad_clip=1.0),
        seed=3, output_dir=str(out), checkpoint_every=100, log_every=1,
        validation=ValidationConfig(every=every, first_seed=6000, count=2, frames=10),
    )


def lines(ax) -> dict[str, list[float]]:
    return {line.get_label(): [float(v) for v in line.get_ydata()] for line in ax.get_lines()}


def test_a_validated_run_writes_curves_with_the_validation_panel(tmp_path):
    Trainer(tiny(tmp_path, every=2)).fit()
    image = cv2.imread(str(tmp_path / "curves.png"))
    assert image is not None and image.shape[1] > image.shape[0] * 2  # three panels side by side
    metrics, validation = read_csv_rows(tmp_path / "metrics.csv"), read_csv_rows(tmp_path / "validation.csv")
    fig = training_curves_figure(metrics, validation)
    assert len(fig.axes) == 3
    assert lines(fig.axes[0])["loss"] == pytest.approx([r["loss"] for r in metrics])
    assert lines(fig.axes[1])["IoU on training crops"] == pytest.approx([r["iou"] for r in metrics])
    val = lines(fig.axes[2])
    assert val["success AUC"] == pytest.approx([r["auc"] for r in validation])
    assert val["precision @20px"] == pytest.approx([r["precision"] for r in validation])
    assert [r["step"] for r in validation] == [2.0, 4.0]


def test_a_run_without_validation_draws_two_panels_and_a_fresh_run_replaces_the_old_plot(tmp_path):
    Trainer(tiny(tmp_path, every=2)).fit()
    first = cv2.imread(str(tmp_path / "curves.png"))
    Trainer(tiny(tmp_path, every=0)).fit()
    second = cv2.imread(str(tmp_path / "curves.png"))
    assert second is not None and second.shape[1] < first.shape[1]  # two panels: no stale validation
    assert len(training_curves_figure(read_csv_rows(tmp_path / "metrics.csv"), []).axes) == 2


def test_an_empty_metrics_file_is_a_clear_error(tmp_path):
    path = tmp_path / "metrics.csv"
    with open(path, "w", newline="") as fh:
        csv.writer(fh).writerow(["step", "loss"])
    with pytest.raises(ValueError, match="no rows to plot"):
        training_curves_plot(path, None, tmp_path / "curves.png")
    assert not (tmp_path / "curves.png").exists()


def test_a_resumed_run_whose_plot_fails_does_not_claim_the_earlier_plot(tmp_path):
    first = Trainer(tiny(tmp_path, every=0))
    first.fit()
    assert first.curves == tmp_path / "curves.png" and first.curves.is_file()
    (tmp_path / "curves.png").unlink()
    (tmp_path / "curves.png").mkdir()  # the plot cannot be written there
    resumed = Trainer(tiny(tmp_path, every=0))
    assert resumed.fit(resume=tmp_path / "last.pt") == tmp_path / "model.pt"
    assert resumed.curves is None
