"""The ``llm`` backend: the paper's five LLM steps over any OpenAI-compatible chat endpoint.

Steps (prompts in :mod:`services.llm_parser.prompts`): 1 attributes (the target's, its parts', and the
ones the text denies), 2 questions, 3 context filtering of spaCy noun chunks, 4 synonym grouping,
5 relations over the allowed names (stated and denied). The fields added for parts and denials are
optional in a reply, so a model or prompt that leaves them out still validates. Every reply is
JSON-schema constrained where the server supports it (``response_format`` ``json_schema``; servers
that refuse it, like llama.cpp's, get ``json_object`` with the schema) and then validated strictly:
values must come from the caption or the allowed lists, unknown relation types and names are
dropped with a warning. A step whose reply stays invalid after one retry falls back to the ``rules``
result for that step, and says so in ``warnings``; an unreachable endpoint makes the whole parse fall
back (``backend`` is then ``rules``). Results are cached by (caption, parts, target, model).
"""

from __future__ import annotations

import json
import logging
import re
import threading
import time
from collections import OrderedDict
from collections.abc import Callable
from typing import Any

import httpx

from services.common.messages import (
    AttributeQuestion,
    AttributeType,
    Intrinsic,
    NegatedAttribute,
    ParsedGoal,
    PartAttribute,
    Relation,
    RelationType,
)
from services.llm_parser import lexicon as lx
from services.llm_parser import prompts as P
from services.llm_parser.backends.rules import Attributes, Extrinsic, RulesParser, analyse
from services.llm_parser.goal_text import GoalText
from services.llm_parser.negation import alternatives, split_denied_context
from services.llm_parser.nlp import noun_chunks, words_of
from services.llm_parser.questions import (
    negated_attribute,
    part_attribute,
    question_is_valid,
    template_questions,
)
from services.llm_parser.relation_set import RelationSet, fold_denied
from services.llm_parser.settings import Settings

NAME = "llm"
log = logging.getLogger(__name__)


class EndpointError(RuntimeError):
    """The endpoint could not be reached or answered with an HTTP error."""


class ReplyError(ValueError):
    """The model's reply is not usable JSON of the expected shape."""


def extract_json(text: str) -> Any:
    """Parse a model reply as JSON, repairing the usual wrappers (code fences, prose around it)."""
    t = text.strip()
    fence = re.search(r"```(?:json)?\s*(.*?)```", t, re.DOTALL)
    if fence:
        t = fence.group(1).strip()
    try:
        return json.loads(t)
    except json.JSONDecodeError:
        pass
    start, end = t.find("{"), t.rfind("}")
    if start >= 0 and end > start:
        try:
            return json.loads(t[start:end + 1])
        except json.JSONDecodeError as exc:
            raise ReplyError(f"malformed JSON ({exc.msg})") from None
    raise ReplyError("no JSON object in the reply")


class ChatClient:
    """Minimal OpenAI-compatible ``/chat/completions`` client (httpx), with response-format fallback."""

    def __init__(self, settings: Settings, transport: httpx.BaseTransport | None = None):
        self.settings = settings
        headers = {"Authorization": f"Bearer {settings.llm_api_key}"} if settings.llm_api_key else {}
        self._http = httpx.Client(base_url=settings.llm_url, timeout=settings.llm_timeout_s, headers=headers,
                                  transport=transport)
        self.response_format = settings.llm_response_format
        self.calls = 0
        self._lock = threading.Lock()

    def close(self) -> None:
        self._http.close()

    def _format(self, name: str, schema: dict) -> dict | None:
        if self.response_format == "json_schema":
            return {"type": "json_schema", "json_schema": {"name": name, "schema": schema, "strict": True}}
        if self.response_format == "json_object":
            return {"type": "json_object", "schema": schema}
        return None

    def chat(self, messages: list[dict], schema: dict, name: str) -> str:
        """One completion; returns the message content. Raises EndpointError."""
        body: dict[str, Any] = {"model": self.settings.llm_model, "messages": messages,
                                "temperature": self.settings.llm_temperature,
                                "max_tokens": self.settings.llm_max_tokens}
        for _ in range(2):
            fmt = self._format(name, schema)
            if fmt is not None:
                body["response_format"] = fmt
            else:
                body.pop("response_format", None)
            with self._lock:
                self.calls += 1
            try:
                r = self._http.post("/chat/completions", json=body)
            except httpx.HTTPError as exc:
                raise EndpointError(f"{type(exc).__name__}: {exc}") from None
            # A server that does not know json_schema answers 400/422 (llama-cpp-python: 500 naming
            # response_format): use json_object with the schema instead, from now on.
            if self.response_format == "json_schema" and (r.status_code in (400, 422) or (
                    r.status_code >= 400 and "response_format" in r.text)):
                log.info("endpoint refused json_schema response_format; using json_object")
                self.response_format = "json_object"
                continue
            if r.status_code >= 400:
                raise EndpointError(f"HTTP {r.status_code}: {r.text[:200]}")
            try:
                return r.json()["choices"][0]["message"]["content"] or ""
            except (ValueError, KeyError, IndexError, TypeError):
                raise ReplyError("response is not an OpenAI chat completion") from None
        raise EndpointError("endpoint refused both json_schema and json_object response formats")


def _norm(s: str) -> str:
    return " ".join(s.lower().replace("grey", "gray").replace("-", " ").split())


class _Session:
    """One parse: runs steps with one retry each, collects warnings, stops calling a dead endpoint."""

    def __init__(self, client: ChatClient, deadline_s: float, warnings: list[str]):
        self.client = client
        self.deadline_s = deadline_s
        self.warnings = warnings
        self.dead: str | None = None
        self.ok_steps: list[str] = []

    def run(self, step: str, system: str, user: str, schema: dict, check: Callable[[Any], Any]) -> Any | None:
        """``check(json) -> value`` raises ReplyError for an unusable reply. None means: fall back."""
        if self.dead is not None:
            return None
        messages = [{"role": "system", "content": system}, {"role": "user", "content": user}]
        last = ""
        for attempt in range(2):
            if time.monotonic() > self.deadline_s:
                self.warnings.append(f"llm {step}: time budget spent; used rules")
                return None
            try:
                content = self.client.chat(messages, schema, step)
            except EndpointError as exc:
                if attempt == 0:
                    continue
                self.dead = str(exc)
                return None
            except ReplyError as exc:
                last = str(exc)
                continue
            try:
                value = check(extract_json(content))
                self.ok_steps.append(step)
                return value
            except (ReplyError, ValueError, TypeError, KeyError, AttributeError) as exc:
                # Any reply a validator cannot digest counts as invalid; it must never fail the parse.
                last = str(exc) or type(exc).__name__
                messages = messages + [{"role": "assistant", "content": content[:2000]},
                                       {"role": "user", "content": f"That reply was not usable: {last}. "
                                                                   "Answer again with the JSON object only."}]
        self.warnings.append(f"llm {step}: reply invalid after one retry ({last}); used rules")
        return None


class LLMParser:
    """The ``llm`` backend. Thread-safe; one HTTP client shared by all parses."""

    name = NAME

    def __init__(self, settings: Settings, rules: RulesParser | None = None,
                 transport: httpx.BaseTransport | None = None):
        self.settings = settings
        self.rules = rules or RulesParser()
        self.client = ChatClient(settings, transport)
        self._cache: OrderedDict[tuple, ParsedGoal] = OrderedDict()
        self._lock = threading.Lock()
        self.cache_hits = 0

    def parse(self, goal: GoalText) -> ParsedGoal:
        key = (goal.caption, goal.intrinsic, goal.extrinsic, goal.target, self.settings.llm_model)
        with self._lock:
            if key in self._cache:
                self._cache.move_to_end(key)
                self.cache_hits += 1
                return self._cache[key].model_copy(deep=True)
        out, cacheable = self._parse(goal)
        if cacheable and self.settings.cache_size:
            with self._lock:
                self._cache[key] = out
                while len(self._cache) > self.settings.cache_size:
                    self._cache.popitem(last=False)
        return out.model_copy(deep=True)

    # ----------------------------------------------------------------------------------------------

    def _parse(self, goal: GoalText) -> tuple[ParsedGoal, bool]:
        base = self.rules.parse(goal)  # fallback per step, and the inferred target if none was given
        target = base.target
        warnings = list(base.warnings)
        s = _Session(self.client, time.monotonic() + 4 * self.settings.llm_timeout_s, warnings)

        attrs = Attributes(base.intrinsic, base.part_attributes, base.negated_attributes)
        questions = base.questions
        if goal.intrinsic:
            got = s.run("attributes", P.ATTRIBUTES_SYSTEM,
                        P.fill(P.ATTRIBUTES_USER, TARGET=target, TEXT=goal.intrinsic), P.attributes_schema(),
                        lambda j: self._check_attributes(j, goal.intrinsic, target, warnings))
            if got is not None:
                attrs = got
            intrinsic = attrs.intrinsic
            questions = template_questions(target, intrinsic)
            if intrinsic.color or intrinsic.shape:
                stated = P.as_json({k: v for k, v in intrinsic.model_dump().items() if v})
                got_q = s.run("questions", P.QUESTIONS_SYSTEM,
                              P.fill(P.QUESTIONS_USER, TARGET=target, ATTRIBUTES=stated), P.questions_schema(),
                              lambda j: self._check_questions(j, target, intrinsic, warnings))
                if got_q is not None:
                    questions = got_q

        ext = Extrinsic(base.context, base.relations, base.negated_relations, base.negated_context)
        if goal.extrinsic:
            got_ctx = self._context_and_relations(s, goal, target, warnings)
            if got_ctx is not None:
                ext = got_ctx
        if s.dead is not None:
            warnings.append(f"llm endpoint unavailable ({s.dead}); fell back to rules")
        backend = NAME if s.ok_steps else "rules"
        out = ParsedGoal(target=target, caption=goal.caption, intrinsic=attrs.intrinsic, questions=questions[:32],
                         context=ext.context, relations=ext.relations, part_attributes=attrs.parts,
                         negated_attributes=attrs.negated, negated_relations=ext.negated_relations,
                         negated_context=ext.negated_context, backend=backend, warnings=warnings)
        return out, s.dead is None

    def _context_and_relations(self, s: _Session, goal: GoalText, target: str,
                               warnings: list[str]) -> Extrinsic | None:
        # Candidates: spaCy noun chunks of the context text, minus sentences that address the parser.
        text = goal.extrinsic
        for a, b in reversed(analyse(goal.extrinsic, target).ignored_spans):
            text = text[:a] + " " + text[b:]
        text = " ".join(text.split())
        phrases = [p for p in noun_chunks(text) if p not in P.RTYPES][:40]
        if not phrases:
            return Extrinsic({target: [target]}, [])
        selected = s.run("filter", P.FILTER_SYSTEM, P.fill(P.FILTER_USER, PHRASES=P.as_json(phrases), TEXT=text),
                         P.filter_schema(phrases), lambda j: self._check_filter(j, phrases, warnings))
        if selected is None:
            return None
        groups = s.run("grouping", P.GROUP_SYSTEM, P.fill(P.GROUP_USER, TERMS=P.as_json(selected), TARGET=target),
                       P.group_schema(selected), lambda j: self._check_groups(j, selected, target, warnings))
        if groups is None:
            return None
        context: dict[str, list[str]] = {target: []}
        for label, terms in groups.items():
            context.setdefault(label, [])
            context[label] += [t for t in terms if t not in context[label]]
        if not context[target]:
            context[target] = [target]
        raw_to_label = {t: lab for lab, ts in context.items() for t in ts}
        allowed = sorted(set(context) | set(raw_to_label))
        rels = s.run("relations", P.RELATIONS_SYSTEM,
                     P.fill(P.RELATIONS_USER, CAPTION=text, ALLOWED_TERMS=P.as_json(allowed), TARGET=target),
                     P.relations_schema(allowed),
                     lambda j: self._check_relations(j, context, raw_to_label, target, warnings))
        if rels is None:
            return None
        stated, denied = rels
        negated_context = split_denied_context(context, {e for r in stated for e in (r.ref, r.tgt)},
                                               {e for r in denied for e in (r.ref, r.tgt)}, target)
        return Extrinsic(context, stated, denied, negated_context)

    # --- validators: raise ReplyError for an unusable reply; drop bad items with a warning ---------

    @staticmethod
    def _obj(j: Any, key: str, kind: type) -> Any:
        if not isinstance(j, dict) or key not in j or not isinstance(j[key], kind):
            raise ReplyError(f"expected an object with '{key}' ({kind.__name__})")
        return j[key]

    def _check_attributes(self, j: Any, text: str, target: str, warnings: list[str]) -> Attributes:
        if not isinstance(j, dict) or not set(j) <= {"color", "shape", "parts", "negated"}:
            raise ReplyError("expected an object with keys color, shape, parts, negated")
        words_in_text = set(re.findall(r"[\w']+", _norm(text)))  # punctuation is not part of a word
        own: dict[str, str | None] = {"color": None, "shape": None}
        for k in own:
            v = j.get(k)
            if v is not None and not isinstance(v, str):
                raise ReplyError(f"{k} must be a string or null")
            own[k] = self._stated(v, k, words_in_text, target, warnings, "attributes")
        parts: list[PartAttribute] = []
        for it in self._items(j, "parts"):
            atype, v, part = self._attribute_item(it, ("part", "atype", "value"), words_in_text, target, warnings)
            if v is None:
                continue
            words = words_of(part)
            if not part or part == target or not all(_norm(w.lower) in words_in_text for w in words):
                warnings.append(f"llm attributes: dropped part '{part[:40]}' (not a part named in the text)")
                continue
            if all((p.part, p.atype.value) != (part, atype) for p in parts):
                parts.append(part_attribute(target, part, AttributeType(atype), v,
                                            plural=words[-1].tag in ("NNS", "NNPS")))
        negated: list[NegatedAttribute] = []
        for it in self._items(j, "negated"):
            atype, v, _ = self._attribute_item(it, ("atype", "value"), words_in_text, target, warnings)
            for alt in alternatives(v) if v is not None else []:
                if own[atype] == alt:
                    warnings.append(f"llm attributes: dropped {atype} '{alt}': both stated and denied")
                    own[atype] = None
                elif all((n.atype.value, n.value) != (atype, alt) for n in negated):
                    negated.append(negated_attribute(target, AttributeType(atype), alt))
        return Attributes(Intrinsic(**own), parts[:16], negated[:16])

    @staticmethod
    def _items(j: dict, key: str) -> list:
        """An optional list field of a reply (older prompts and small models leave it out)."""
        items = j.get(key, [])
        if not isinstance(items, list):
            raise ReplyError(f"'{key}' must be a list")
        return items

    def _attribute_item(self, it: Any, keys: tuple[str, ...], words_in_text: set[str], target: str,
                        warnings: list[str]) -> tuple[str, str | None, str]:
        """(atype, value or None when unusable, part) of one ``parts`` / ``negated`` item."""
        if not isinstance(it, dict) or set(it) != set(keys) or it.get("atype") not in P.ATYPES \
                or not all(isinstance(it[k], str) for k in keys):
            warnings.append(f"llm attributes: dropped a malformed item ({str(it)[:40]})")
            return "color", None, ""
        part = " ".join(it.get("part", "").lower().split())[:64]
        return it["atype"], self._stated(it["value"], it["atype"], words_in_text, target, warnings,
                                         "attributes"), part

    @staticmethod
    def _stated(v: str | None, k: str, words_in_text: set[str], target: str, warnings: list[str],
                step: str) -> str | None:
        """``v`` if it is a ``k`` (colour / shape) the text states in its own words, else None."""
        if v is None or v.strip().lower() in ("", "null", "none", "n/a"):
            return None
        v = " ".join(v.lower().split())[:64]
        toks = [t for t in re.split(r"[\s,]+", v) if t]
        ok_kind = any(lx.is_color_word(t) for t in toks) if k == "color" else any(lx.is_shape_word(t) for t in toks)
        in_text = all(_norm(t) in words_in_text or t in ("and", "with", "or") for t in toks)
        if ok_kind and in_text and target not in v:
            return v
        warnings.append(f"llm {step}: dropped {k} '{v}' (not a {k} stated in the text)")
        return None

    def _check_questions(self, j: Any, target: str, intrinsic: Intrinsic,
                         warnings: list[str]) -> list[AttributeQuestion]:
        items = self._obj(j, "questions", list)
        out: list[AttributeQuestion] = []
        dropped = 0
        for it in items:
            if isinstance(it, dict) and it.get("atype") in ("color", "shape") and isinstance(it.get("q"), str) \
                    and question_is_valid(it["q"], it["atype"], target, intrinsic):
                out.append(AttributeQuestion(atype=AttributeType(it["atype"]), q=it["q"].strip()))
            else:
                dropped += 1
        if dropped:
            warnings.append(f"llm questions: dropped {dropped} question(s) not naming the {target} and value")
        # Two or more paraphrases per present attribute: top up from the templates.
        for atype, value in (("color", intrinsic.color), ("shape", intrinsic.shape)):
            if value and sum(q.atype.value == atype for q in out) < 2:
                warnings.append(f"llm questions: too few {atype} questions; added template questions")
                have = {q.q for q in out}
                out += [q for q in template_questions(target, intrinsic) if q.atype.value == atype and q.q not in have]
        return out

    def _check_filter(self, j: Any, phrases: list[str], warnings: list[str]) -> list[str]:
        items = self._obj(j, "selected", list)
        allowed = {p.lower(): p for p in phrases}
        out: list[str] = []
        for it in items:
            p = allowed.get(it.strip().lower()) if isinstance(it, str) else None
            if p is None:
                warnings.append(f"llm filter: dropped '{str(it)[:40]}' (not a candidate phrase)")
            elif p.split()[-1] in lx.NON_OBJECTS or p.split()[-1].rstrip("s") in lx.NON_OBJECTS:
                warnings.append(f"llm filter: dropped '{p}' (a direction, region or room, not an object)")
            elif p not in out:
                out.append(p)
        return out

    def _check_groups(self, j: Any, terms: list[str], target: str, warnings: list[str]) -> dict[str, list[str]]:
        items = self._obj(j, "groups", list)
        remaining = list(terms)
        groups: dict[str, list[str]] = {}
        tcanon = lx.canonical_of(target) or target
        for g in items:
            if not isinstance(g, dict) or not isinstance(g.get("label"), str) or not isinstance(g.get("terms"), list):
                raise ReplyError("each group needs a string 'label' and a list 'terms'")
            members: list[str] = []
            for t in g["terms"]:
                if isinstance(t, str) and t in remaining and t not in members:
                    members.append(t)
            if len(members) != len(g["terms"]):
                warnings.append(f"llm grouping: dropped unknown or repeated terms in '{g['label'][:40]}'")
            if not members:
                continue
            for t in members:
                remaining.remove(t)
            # Repair: members the lexicon knows as different categories ("mirror", "bed") are split
            # into their own groups; the rest keep the model's label.
            by_canon: dict[str | None, list[str]] = {}
            for t in members:
                by_canon.setdefault(self._head_canonical(t), []).append(t)
            known = [c for c in by_canon if c is not None]
            if len(known) > 1 or (known and None in by_canon and len(by_canon) > 1):
                warnings.append(f"llm grouping: split group '{g['label'][:40]}' into known categories")
                for c, ts in by_canon.items():
                    lab = self._label(c if c is not None else g["label"], ts, target, tcanon)
                    groups.setdefault(lab, []).extend(ts)
                continue
            groups.setdefault(self._label(g["label"], members, target, tcanon), []).extend(members)
        for t in remaining:  # every phrase belongs to some group
            groups.setdefault(self._label(t, [t], target, tcanon), []).append(t)
        return groups

    @staticmethod
    def _head_canonical(phrase: str) -> str | None:
        words = phrase.lower().split()
        for n in range(len(words), 0, -1):  # longest known tail: "dark wooden coffee table" -> coffee table
            c = lx.canonical_of(" ".join(words[-n:]))
            if c is None and words[-1].endswith("s"):
                c = lx.canonical_of(" ".join(words[-n:])[:-1])
            if c is not None:
                return c
        return None

    def _label(self, label: str, members: list[str], target: str, tcanon: str) -> str:
        """Canonical label of a group: the target string if it names the target; otherwise the
        lexicon's common name of its members (or of the model's label); else the label, tidied. What
        the members are decides over what the model called them."""
        member_canons = [c for c in (self._head_canonical(m) for m in members) if c is not None]
        if any(m.lower() == target for m in members) or tcanon in member_canons:
            return target
        if member_canons:
            return member_canons[0]
        label_canon = self._head_canonical(label)
        if label.strip().lower() == target or label_canon == tcanon:
            return target
        if label_canon is not None:
            return label_canon
        tidy = " ".join(re.sub(r"[^a-z0-9 ]", " ", label.lower().replace("_", " ")).split()[:4])
        return tidy or members[0].lower()

    def _check_relations(self, j: Any, context: dict[str, list[str]], raw_to_label: dict[str, str], target: str,
                         warnings: list[str]) -> tuple[list[Relation], list[Relation]]:
        """(stated, denied) relations of a reply; ``negated`` is optional (older prompts lack it)."""
        items = self._obj(j, "relations", list)
        denied_items = self._items(j, "negated")

        def resolve(name: Any) -> str | None:
            if not isinstance(name, str):
                return None
            n = name.strip().lower()
            if n in ("it", "its", "the target", "the one"):
                return target
            if n in context:
                return n
            return raw_to_label.get(n)

        stated = self._relation_items(items, resolve, "relations", warnings)
        denied = self._relation_items(denied_items, resolve, "negated relations", warnings)
        kept, dropped = fold_denied([(r.ref, r.tgt, r.rtype.value) for r in denied],
                                    [(r.ref, r.tgt, r.rtype.value) for r in stated])
        warnings += [f"llm negated relations: dropped ({ref}, {tgt}, {rtype}): also stated" for ref, tgt, rtype in dropped]
        return stated[:32], [Relation(ref=a, tgt=b, rtype=RelationType(c)) for a, b, c in kept][:16]

    @staticmethod
    def _relation_items(items: list, resolve: Callable[[Any], str | None], what: str,
                        warnings: list[str]) -> list[Relation]:
        out: list[Relation] = []
        seen = RelationSet()
        for it in items:
            if not isinstance(it, dict):
                warnings.append(f"llm {what}: dropped a non-object item")
                continue
            ref, tgt, rtype = resolve(it.get("ref")), resolve(it.get("tgt")), it.get("rtype")
            if rtype not in P.RTYPES:
                warnings.append(f"llm {what}: dropped unknown rtype '{str(rtype)[:20]}'")
                continue
            if ref is None or tgt is None:
                warnings.append(f"llm {what}: dropped ({str(it.get('ref'))[:30]}, {str(it.get('tgt'))[:30]}) "
                                "naming an object not in the allowed list")
                continue
            verdict = seen.add(ref, tgt, rtype)
            if verdict == "contradiction":
                warnings.append(f"llm {what}: dropped contradictory ({ref}, {tgt}, {rtype})")
            elif verdict == "added":
                out.append(Relation(ref=ref, tgt=tgt, rtype=RelationType(rtype)))
        return out
