"""IN-DCNN's command line: train it on a swivel recording and save its weights, or print Table I.

``train`` makes the shipped weights again, byte for byte::

    python -m operators.swivel.in_dcnn train recordings/swivel.mcap operators/swivel/weights/in_dcnn.pt

and ``python -m operators.swivel.in_dcnn evaluate recordings/swivel.mcap`` prints Table I's RMSE for every model
(:data:`operators.swivel.in_dcnn.evaluation.MODELS`).
"""

from __future__ import annotations

import argparse
import time

from flowcore.errors import RecordingError
from flowcore.files import WriteRefused
from operators.swivel.in_dcnn.evaluation import MODELS, evaluate, load_trajectories
from operators.swivel.in_dcnn.method import INDCNN
from operators.weights_file import check_weights


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(prog="python -m operators.swivel.in_dcnn", description=__doc__.split("\n")[0])
    commands = parser.add_subparsers(dest="command", required=True)
    train = commands.add_parser("train", help="train IN-DCNN (defaults) on a recording's train trajectory, save")
    train.add_argument("recording")
    train.add_argument("weights")
    table = commands.add_parser("evaluate", help="Table I: every model's RMSE on test1-4")
    table.add_argument("recording")
    args = parser.parse_args(argv)
    if args.command == "train":
        try:  # refused before training, not after it
            check_weights(args.weights, {args.recording: "the recording trained on"})
        except WriteRefused as error:
            parser.error(str(error))
    try:
        train_set = load_trajectories(args.recording)["train"]
    except RecordingError as error:  # not there, not MCAP: one line, not a traceback
        parser.error(str(error))
    except KeyError:
        parser.error(
            f"{args.recording}: holds no train trajectory (keys swivel/train/hand_pose and swivel/train/swivel_angle); "
            f"give a swivel recording, such as recordings/swivel.mcap"
        )
    if args.command == "train":
        model = INDCNN()
        model.learn_many(train_set["X"], train_set["y"])
        try:
            model.save(args.weights)
        except WriteRefused as error:  # a file put there during the training
            parser.error(str(error))
        except OSError as error:  # a full disk: one line, not a traceback
            parser.error(f"{args.weights}: cannot write the weights: {error.strerror}")
        return
    for name, kind in MODELS.items():
        model = kind()
        start = time.perf_counter()
        model.learn_many(train_set["X"], train_set["y"])
        print(f"{name}: trained in {time.perf_counter() - start:.2f} s")
        for trajectory, result in evaluate(model, args.recording).items():
            print(
                f"  {trajectory}: "
                + ", ".join(
                    f"{key} {value:.4f}" if isinstance(value, float) else f"{key} {value}"
                    for key, value in result.items()
                )
            )


if __name__ == "__main__":
    main()
