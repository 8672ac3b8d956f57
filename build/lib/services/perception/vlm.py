"""VLM questions about an outlined instance: the prompts, the image annotation, strict reply parsing, and
two clients (Qwen2.5-VL through transformers, or any OpenAI-compatible vision endpoint).

Replies must be JSON objects with one number (``{"prob": p}`` in [0, 1], ``{"score": s}`` integer 0..15).
Anything else (prose, an out-of-range or non-integer score, two keys) counts as Unknown (score 7) or
probability 0.5, with a warning, so a chatty model never flips a verification.
"""

from __future__ import annotations

import base64
import json
import logging
import re
import threading
from typing import Any, Protocol

import cv2
import numpy as np

log = logging.getLogger(__name__)
UNKNOWN_SCORE = 7
UNKNOWN_PROB = 0.5

CATEGORY_PROMPT = (
    'Does the outlined region show an instance of the category "{category}"? Look only at the pixels inside '
    "the outline; ignore the rest of the picture. Treat the outlined region as one candidate object, even if "
    "the outline is faint. If the region is tiny, blurred, occluded or ambiguous, answer close to 0.5. "
    'Reply with JSON only: {{"prob": <number between 0 and 1>}}, the probability that it is a {category}.')
ATTRIBUTE_PROMPT = (
    "You judge images strictly. Using only this image, score whether the claim about the outlined object is "
    "true, as an integer from 0 to 15: 0-4 means NO, 11-15 means YES, 5-10 means UNKNOWN (only when the "
    "view does not allow a decision). Question about the outlined object: {question} "
    'Reply with JSON only: {{"score": <integer 0..15>}}')

_FENCE = re.compile(r"^\s*```(?:json)?\s*(.*?)\s*```\s*$", re.DOTALL)


def _one_number(text: str, key: str) -> tuple[float | None, str | None]:
    body = text.strip()
    fenced = _FENCE.match(body)
    if fenced:
        body = fenced.group(1)
    try:
        obj = json.loads(body)
    except (json.JSONDecodeError, ValueError):
        return None, f"VLM reply is not JSON: {text[:80]!r}"
    if not isinstance(obj, dict) or list(obj) != [key]:
        return None, f"VLM reply must be {{\"{key}\": number}}, got {text[:80]!r}"
    val = obj[key]
    if isinstance(val, bool) or not isinstance(val, (int, float)) or not np.isfinite(val):
        return None, f"VLM reply {key} is not a number: {val!r}"
    return float(val), None


def parse_probability(text: str) -> tuple[float, list[str]]:
    """``{"prob": p}`` -> p in [0, 1]; anything else -> 0.5 with a warning."""
    val, err = _one_number(text, "prob")
    if err is None and not 0.0 <= val <= 1.0:
        err = f"VLM probability {val} outside [0, 1]"
    if err is not None:
        log.warning(err)
        return UNKNOWN_PROB, [err + "; counted as 0.5"]
    return val, []


def parse_score(text: str) -> tuple[int, list[str]]:
    """``{"score": s}`` with integer s in 0..15 -> s; anything else -> Unknown (7) with a warning."""
    val, err = _one_number(text, "score")
    if err is None and (val != int(val) or not 0 <= val <= 15):
        err = f"VLM score {val} is not an integer in 0..15"
    if err is not None:
        log.warning(err)
        return UNKNOWN_SCORE, [err + "; counted as Unknown"]
    return int(val), []


def outline(rgb: np.ndarray, mask: np.ndarray, colour: tuple[int, int, int] = (255, 0, 0),
            thickness_px: int | None = None) -> np.ndarray:
    """A copy of the frame with the mask's outline drawn (the VLM judges the outlined region)."""
    img = np.ascontiguousarray(rgb.copy())
    m = np.asarray(mask, np.uint8)
    contours, _ = cv2.findContours(m, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_SIMPLE)
    t = thickness_px or max(2, int(round(min(rgb.shape[:2]) / 160)))
    cv2.drawContours(img, contours, -1, colour, t)
    return img


class VisionLanguageModel(Protocol):
    def ask(self, image_rgb: np.ndarray, prompt: str) -> str:
        """The model's raw text reply to ``prompt`` about ``image_rgb``."""


class QwenVL:
    """Qwen2.5-VL through transformers (greedy decoding).

    Inputs are built as the Qwen processor builds them: the chat template renders the image as one
    ``<|image_pad|>``, which is expanded to one token per merged patch of the image grid.
    """

    IMAGE_PAD = "<|image_pad|>"

    def __init__(self, model: Any, tokenizer: Any, image_processor: Any, chat_template: str | None = None,
                 max_new_tokens: int = 24):
        self.model = model.eval()
        self.tokenizer = tokenizer
        self.image_processor = image_processor
        self.chat_template = chat_template or getattr(tokenizer, "chat_template", None)
        if not self.chat_template:
            raise ValueError("Qwen2.5-VL needs a chat template (tokenizer_config or chat_template.json)")
        self.max_new_tokens = max_new_tokens
        self.merge = int(getattr(model.config.vision_config, "spatial_merge_size", 2))
        self._lock = threading.Lock()

    @classmethod
    def load(cls, path: str, device: str = "cpu", dtype: Any = None, max_new_tokens: int = 24) -> QwenVL:
        from pathlib import Path

        from transformers import AutoImageProcessor, AutoTokenizer, Qwen2_5_VLForConditionalGeneration

        model = Qwen2_5_VLForConditionalGeneration.from_pretrained(path, dtype=dtype).to(device)
        tok = AutoTokenizer.from_pretrained(path)
        template = None
        tfile = Path(path) / "chat_template.json"
        if tfile.is_file():
            template = json.loads(tfile.read_text())["chat_template"]
        return cls(model, tok, AutoImageProcessor.from_pretrained(path), template, max_new_tokens)

    def inputs(self, image_rgb: np.ndarray, prompt: str) -> dict[str, Any]:
        """Token ids, attention mask, pixel values and image grid for one image + one question."""
        from PIL import Image

        messages = [{"role": "user", "content": [{"type": "image"}, {"type": "text", "text": prompt}]}]
        text = self.tokenizer.apply_chat_template(messages, chat_template=self.chat_template, tokenize=False,
                                                  add_generation_prompt=True)
        img = self.image_processor(images=[Image.fromarray(image_rgb)], return_tensors="pt")
        n_pad = int(img["image_grid_thw"][0].prod()) // (self.merge ** 2)
        if text.count(self.IMAGE_PAD) != 1:
            raise ValueError("chat template must render exactly one image placeholder")
        text = text.replace(self.IMAGE_PAD, self.IMAGE_PAD * n_pad)
        tok = self.tokenizer([text], return_tensors="pt")
        return {"input_ids": tok["input_ids"], "attention_mask": tok["attention_mask"],
                "pixel_values": img["pixel_values"], "image_grid_thw": img["image_grid_thw"]}

    def ask(self, image_rgb: np.ndarray, prompt: str) -> str:
        import torch

        p = next(self.model.parameters())
        inputs = {k: v.to(p.device) for k, v in self.inputs(image_rgb, prompt).items()}
        inputs["pixel_values"] = inputs["pixel_values"].to(p.dtype)
        with self._lock, torch.inference_mode():
            out = self.model.generate(**inputs, max_new_tokens=self.max_new_tokens, do_sample=False)
        new = out[:, inputs["input_ids"].shape[1]:]
        return self.tokenizer.batch_decode(new, skip_special_tokens=True)[0]


class OpenAIVision:
    """Any OpenAI-compatible chat endpoint with image input (vLLM, Ollama, llama.cpp server)."""

    def __init__(self, base_url: str, model: str, timeout_s: float = 30.0, max_tokens: int = 24,
                 api_key: str | None = None, transport: Any = None):
        import httpx

        headers = {"Authorization": f"Bearer {api_key}"} if api_key else {}
        self.model = model
        self.max_tokens = max_tokens
        self.client = httpx.Client(base_url=base_url.rstrip("/"), timeout=timeout_s, headers=headers,
                                   transport=transport)

    def ask(self, image_rgb: np.ndarray, prompt: str) -> str:
        ok, buf = cv2.imencode(".jpg", np.ascontiguousarray(image_rgb[..., ::-1]), [cv2.IMWRITE_JPEG_QUALITY, 90])
        url = "data:image/jpeg;base64," + base64.b64encode(buf.tobytes()).decode()
        body = {"model": self.model, "temperature": 0.0, "max_tokens": self.max_tokens,
                "messages": [{"role": "user", "content": [{"type": "image_url", "image_url": {"url": url}},
                                                          {"type": "text", "text": prompt}]}]}
        r = self.client.post("/chat/completions", json=body)
        r.raise_for_status()
        return str(r.json()["choices"][0]["message"]["content"] or "")
