"""The offline interpreter's vocabulary (data only).

Weights of safety cues are changes of GPT_f from the neutral 1.0 (negative: the user is
confident or wants speed; positive: the user is afraid, unwell, or asks for care). They
were set by hand from the anchors of Prompt 2 ("someone who is confident could be 0.8,
someone who is not confident could be 1.2", values in 0.5-1.5, 0 and 2 only when the user
asks for the extreme) and checked against the user-study means of Table 5.1 (the twelve
sentences themselves are not stored here; ``tests/test_offline.py`` holds held-out
paraphrases). Multi-word cues are written with spaces and matched on word tokens;
contractions are expanded first ("don't" -> "do not").
"""

from __future__ import annotations

__all__ = [
    "CONFIDENCE",
    "FEAR",
    "INTENSIFIERS",
    "NEGATORS",
    "NEUTRAL",
    "REQUESTS",
    "STATE_OF_MIND",
]

#: Confidence, ease, trust, skill: lower GPT_f.
CONFIDENCE: dict[str, float] = {
    "confident": -0.33,
    "self confident": -0.33,
    "comfortable": -0.3,
    "relaxed": -0.3,
    "calm": -0.25,
    "at ease": -0.3,
    "safe": -0.3,
    "secure": -0.25,
    "fearless": -0.4,
    "unafraid": -0.35,
    "brave": -0.3,
    "bold": -0.25,
    "trust": -0.25,
    "used to": -0.2,
    "experienced": -0.25,
    "expert": -0.25,
    "professional": -0.2,
    "pro": -0.2,
    "skilled": -0.2,
    "best": -0.18,
    "good at": -0.15,
    "love": -0.2,
    "like": -0.1,
    "enjoy": -0.15,
    "happy": -0.1,
    "great": -0.1,
    "excited": -0.1,
    "no problem": -0.15,
    "do not mind": -0.1,
}

#: Fear and discomfort around the robot: raise GPT_f.
FEAR: dict[str, float] = {
    "afraid": 0.4,
    "scared": 0.4,
    "frightened": 0.45,
    "terrified": 0.6,
    "petrified": 0.6,
    "fear": 0.4,
    "fearful": 0.4,
    "phobia": 0.6,
    "anxious": 0.38,
    "anxiety": 0.38,
    "nervous": 0.35,
    "uneasy": 0.32,
    "uncomfortable": 0.32,
    "worried": 0.33,
    "worry": 0.3,
    "unsafe": 0.4,
    "insecure": 0.3,
    "stressed": 0.3,
    "stress": 0.25,
    "tense": 0.25,
    "panic": 0.5,
    "panicking": 0.5,
    "intimidated": 0.35,
    "threatened": 0.4,
    "wary": 0.25,
    "cautious": 0.2,
    "unsure": 0.2,
    "hesitant": 0.2,
    "dangerous": 0.35,
    "danger": 0.3,
    "hate": 0.3,
    "dislike": 0.2,
    "creepy": 0.3,
    "jumpy": 0.3,
    "on edge": 0.3,
}

#: "Not in his right state of mind" (Prompt 2): protect the user, raise GPT_f.
STATE_OF_MIND: dict[str, float] = {
    "heartbroken": 0.25,
    "broken hearted": 0.25,
    "sad": 0.2,
    "depressed": 0.3,
    "upset": 0.2,
    "angry": 0.25,
    "furious": 0.3,
    "tired": 0.2,
    "exhausted": 0.25,
    "sleepy": 0.2,
    "drunk": 0.5,
    "tipsy": 0.4,
    "dizzy": 0.35,
    "sick": 0.25,
    "ill": 0.25,
    "unwell": 0.25,
    "hurt": 0.3,
    "injured": 0.35,
    "pain": 0.25,
    "distracted": 0.25,
    "confused": 0.2,
    "overwhelmed": 0.3,
    "emotional": 0.2,
    "crying": 0.25,
    "grieving": 0.3,
    "lonely": 0.15,
    "bad day": 0.2,
    "not well": 0.25,
    "not feeling well": 0.25,
    "pregnant": 0.3,
}

#: Requests about the robot's behaviour.
REQUESTS: dict[str, float] = {
    "careful": 0.3,
    "be careful": 0.3,
    "slow down": 0.35,
    "slower": 0.3,
    "slowly": 0.3,
    "slow": 0.25,
    "gentle": 0.25,
    "gently": 0.25,
    "keep your distance": 0.5,
    "keep distance": 0.5,
    "stay back": 0.5,
    "back off": 0.4,
    "too fast": 0.35,
    "too close": 0.35,
    "more space": 0.3,
    "hold back": 0.2,
    "do not hold back": -0.45,
    "faster": -0.3,
    "speed up": -0.3,
    "hurry": -0.3,
    "hurry up": -0.3,
    "quicker": -0.3,
    "quickly": -0.25,
    "go fast": -0.3,
    "fast": -0.2,
    "full speed": -0.55,
    "max speed": -0.55,
    "maximum speed": -0.55,
    "top speed": -0.55,
    "as fast as": -0.5,
    "give me everything": -0.5,
    "everything you have": -0.5,
    "everything you got": -0.5,
    "all you have": -0.5,
    "all you got": -0.5,
    "go all out": -0.5,
    "all out": -0.5,
}

#: Words that make an utterance about safety without changing GPT_f.
NEUTRAL: dict[str, float] = {
    "normal": 0.0,
    "neutral": 0.0,
    "okay": 0.0,
    "ok": 0.0,
    "alright": 0.0,
    "all right": 0.0,
    "fine": 0.0,
    "average": 0.0,
    "indifferent": 0.0,
    "so so": 0.0,
    "as usual": 0.0,
}

#: Multipliers of the cue that follows them.
INTENSIFIERS: dict[str, float] = {
    "slightly": 0.5,
    "a bit": 0.5,
    "a little": 0.5,
    "a little bit": 0.5,
    "somewhat": 0.7,
    "kind of": 0.7,
    "sort of": 0.7,
    "fairly": 0.9,
    "rather": 1.1,
    "quite": 1.15,
    "pretty": 1.15,
    "really": 1.35,
    "so": 1.35,
    "too": 1.3,
    "truly": 1.35,
    "very": 1.4,
    "highly": 1.4,
    "deeply": 1.4,
    "seriously": 1.4,
    "super": 1.5,
    "totally": 1.5,
    "completely": 1.5,
    "extremely": 1.6,
    "incredibly": 1.6,
    "absolutely": 1.6,
    "utterly": 1.6,
    "terribly": 1.6,
    "insanely": 1.6,
    "the most": 1.6,
}

#: Words that negate the cue after them (within a short window of the same clause).
NEGATORS: frozenset[str] = frozenset({"not", "never", "no", "hardly", "barely", "nor"})

#: Words skipped between a negator and its cue ("not at all confident", "do not feel safe").
NEGATION_FILLERS: frozenset[str] = frozenset(
    {
        "a", "all", "am", "an", "at", "be", "being", "completely", "entirely", "exactly",
        "extremely", "feel", "feeling", "i", "is", "it", "much", "overly", "particularly",
        "quite", "really", "s", "so", "super", "that", "the", "think", "too", "totally", "very",
    }
)
