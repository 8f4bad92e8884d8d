"""Trainer for maritime-roi's autoencoder: sea video in, the library's ONNX model out.

Modules: `data` (SeaDronesSee/COCO folders, image folders, Y4M; sequences of n+1 frames
at the library's analysis scale), `model` (the autoencoder the library's executor runs),
`losses` (L1, box-masked "naive" and bounded "adversarial" objectives), `export`
(ONNX with the model contract's metadata, int8 QDQ by onnxruntime), `cli` (the
`python -m mroi_train` command).
"""
