"""Word lists of the goal parser: indoor object categories with synonym groups, colours, shapes,
materials and the words that are never objects (directions, regions, rooms, structure).

Canonical labels are the plain lower-case common nouns the rest of the stack uses (docs/step-loop.md,
"Categories"): couch -> sofa, television -> tv, bedside table -> nightstand. Every surface form is
written in its singular (lemma) form, words separated by single spaces; the matcher compares lemmas,
so plurals ("two armchairs") match without listing them.

Where the embedded simulator (services/sim) names a category, the label here is the same word, so
that parsed goals and the simulator's ground truth speak one vocabulary.

The lists are general English for indoor scenes (homes, offices, hotels), not tuned to a test set.
"""

from __future__ import annotations

from functools import lru_cache


def _words(block: str) -> list[str]:
    """A whitespace-separated word block (keeps long word lists readable)."""
    return block.split()


# canonical label -> other surface forms (synonyms, spelling variants, common multi-word names).
CATEGORIES: dict[str, tuple[str, ...]] = {
    # seating
    "sofa": ("couch", "settee", "loveseat", "love seat", "sectional", "sectional sofa", "davenport",
             "chesterfield", "futon", "divan"),
    "armchair": ("arm chair", "easy chair", "lounge chair", "club chair", "wingback chair", "recliner",
                 "reclining chair", "accent chair"),
    "chair": ("seat", "side chair", "wooden chair", "folding chair", "rocking chair", "rocker", "high chair", "child seat"),
    "office chair": ("desk chair", "swivel chair", "computer chair", "task chair", "gaming chair"),
    "dining chair": ("kitchen chair",),
    "stool": ("bar stool", "barstool", "step stool", "counter stool"),
    "ottoman": ("footstool", "foot stool", "pouf", "pouffe", "footrest", "foot rest", "hassock"),
    "bench": ("settle", "piano bench", "storage bench", "window seat"),
    "bean bag": ("beanbag", "bean bag chair", "beanbag chair"),
    # tables and surfaces
    "table": ("side table", "end table", "accent table", "console table", "round table", "folding table",
              "occasional table"),
    "coffee table": ("cocktail table", "center table", "centre table", "tea table"),
    "dining table": ("kitchen table", "dinner table", "breakfast table"),
    "desk": ("writing desk", "computer desk", "office desk", "study desk", "work desk", "workstation",
             "secretary desk"),
    "nightstand": ("night stand", "bedside table", "night table", "bedside cabinet", "bedside stand",
                   "bedside drawer", "nightstand table"),
    "counter": ("countertop", "counter top", "kitchen counter", "worktop", "kitchen island", "island",
                "breakfast bar", "bar counter", "bathroom counter"),
    "vanity": ("vanity table", "dressing table", "makeup table", "vanity unit", "bathroom vanity"),
    "tv stand": ("tv cabinet", "tv console", "media console", "entertainment center", "media cabinet",
                 "tv unit", "television stand", "media center"),
    # storage
    "cabinet": ("cupboard", "cabinet door", "storage cabinet", "wall cabinet", "filing cabinet",
                "file cabinet", "china cabinet", "display cabinet", "sideboard", "buffet", "credenza",
                "hutch", "medicine cabinet", "bathroom cabinet", "locker"),
    "kitchen cabinet": ("kitchen cupboard", "kitchen cabinets", "upper cabinet", "base cabinet"),
    "dresser": ("chest of drawers", "chest of drawer", "bureau", "drawer chest", "drawer unit",
                "tallboy", "lowboy", "highboy"),
    "wardrobe": ("closet", "armoire", "clothes closet", "wardrobe closet", "closet door"),
    "bookshelf": ("bookcase", "book shelf", "book case", "shelving unit", "bookshelves", "shelf unit",
                  "etagere"),
    "shelf": ("wall shelf", "floating shelf", "ledge", "shelving", "rack", "wall rack"),
    "chest": ("trunk", "toy chest", "storage chest", "hope chest", "blanket chest"),
    "box": ("storage box", "cardboard box", "crate", "bin", "storage bin", "container", "tote"),
    "basket": ("laundry basket", "wicker basket", "hamper", "laundry hamper"),
    "coat rack": ("coat stand", "hat stand", "hat rack", "coat hook", "hook", "hanger rack", "clothes rack"),
    "shoe rack": ("shoe cabinet", "shoe shelf", "shoe stand"),
    # beds and bedding
    "bed": ("bunk", "double bed", "single bed", "king bed", "queen bed", "bunk bed", "daybed", "day bed", "crib",
            "cot", "bedframe", "bed frame"),
    "cushion": ("pillow", "throw pillow", "seat cushion", "bolster", "decorative pillow", "scatter cushion"),
    "blanket": ("throw", "quilt", "duvet", "comforter", "bedspread", "bed cover", "throw blanket"),
    "mattress": (),
    "headboard": ("bed head",),
    # appliances and electronics
    "tv": ("television", "television set", "tv set", "flat screen", "flatscreen", "flat-screen tv",
           "smart tv", "screen tv"),
    "monitor": ("computer monitor", "computer screen", "computer display"),
    "laptop": ("notebook computer", "laptop computer"),
    "computer": ("desktop computer", "pc", "desktop pc", "computer tower", "cpu tower"),
    "keyboard": ("computer keyboard",),
    "printer": ("printer scanner", "copier"),
    "speaker": ("loudspeaker", "stereo speaker", "soundbar", "sound bar", "subwoofer"),
    "stereo": ("hi-fi", "hifi", "sound system", "radio", "record player", "turntable"),
    "telephone": ("phone", "landline"),
    "refrigerator": ("fridge", "freezer", "mini fridge", "minifridge", "icebox"),
    "stove": ("oven", "cooker", "kitchen range", "range cooker", "stovetop", "cooktop", "hob"),
    "microwave": ("microwave oven",),
    "dishwasher": ("dish washer",),
    "washing machine": ("washer", "laundry machine", "clothes washer"),
    "dryer": ("clothes dryer", "tumble dryer", "tumble drier"),
    "toaster": ("toaster oven",),
    "coffee maker": ("coffee machine", "espresso machine", "coffeemaker"),
    "kettle": ("electric kettle", "teapot", "tea kettle"),
    "blender": ("mixer", "food processor"),
    "range hood": ("extractor hood", "cooker hood", "exhaust hood"),
    "fan": ("ceiling fan", "standing fan", "desk fan", "floor fan"),
    "air conditioner": ("ac unit", "air conditioning unit", "aircon"),
    "radiator": ("heater", "space heater", "heating radiator", "radiator cover"),
    "fireplace": ("hearth", "fire place", "mantel", "mantelpiece", "wood stove", "fireplace mantel"),
    "vacuum cleaner": ("vacuum", "hoover"),
    "iron": ("clothes iron",),
    "ironing board": (),
    "router": ("wifi router", "modem"),
    "game console": ("video game console", "console", "playstation", "xbox"),
    "remote": ("remote control", "tv remote"),
    # lighting
    "lamp": ("table lamp", "desk lamp", "floor lamp", "wall lamp", "bedside lamp", "standing lamp", "reading lamp",
             "lampshade", "lamp shade"),
    "light": ("ceiling light", "light fixture", "pendant light", "pendant lamp", "spotlight", "sconce", "ceiling lamp",
              "wall light", "wall sconce", "lantern", "downlight", "light bulb", "bulb"),
    "chandelier": (),
    # decor
    "picture": ("painting", "photo", "photograph", "picture frame", "photo frame", "artwork",
                "art piece", "canvas", "art print", "portrait", "poster", "wall art", "framed picture",
                "framed photo", "framed print", "drawing", "illustration"),
    "mirror": ("wall mirror", "vanity mirror", "full-length mirror", "looking glass", "mirror frame"),
    "clock": ("wall clock", "alarm clock", "grandfather clock", "desk clock"),
    "vase": ("flower vase", "urn", "jar"),
    "plant": ("potted plant", "houseplant", "house plant", "flower pot", "flowerpot", "planter",
              "plant pot", "pot plant", "succulent", "cactus", "fern", "bonsai", "orchid", "palm",
              "flower", "bouquet"),
    "candle": ("candlestick", "candle holder", "tea light"),
    "statue": ("sculpture", "figurine", "bust", "statuette", "ornament", "decoration", "decorative object"),
    "rug": ("carpet", "area rug", "mat", "doormat", "floor mat", "bath mat", "bathmat", "runner"),
    "curtain": ("drape", "drapery", "window curtain", "shower curtain", "blind", "window blind",
                "roller blind", "window shade", "shutter", "valance"),
    "globe": ("world globe",),
    "trophy": ("award",),
    "calendar": (),
    "whiteboard": ("white board", "dry erase board", "blackboard", "chalkboard", "bulletin board",
                   "corkboard", "notice board"),
    # kitchen and dining
    "sink": ("kitchen sink", "basin", "washbasin", "wash basin", "bathroom sink"),
    "faucet": ("tap",),
    "bowl": ("fruit bowl", "salad bowl", "dish"),
    "plate": ("dinner plate", "platter", "tray", "serving tray"),
    "cup": ("mug", "coffee mug", "teacup", "tea cup", "glass", "wine glass", "tumbler"),
    "bottle": ("water bottle", "wine bottle"),
    "pot": ("cooking pot", "saucepan", "pan", "frying pan", "skillet", "wok"),
    "cutting board": ("chopping board",),
    "knife block": ("knife holder",),
    "dish rack": ("drying rack", "dish drainer", "dish drying rack"),
    "paper towel": ("paper towel holder", "paper towel roll", "kitchen roll"),
    "fruit": ("apple", "banana", "orange fruit"),
    # bathroom
    "toilet": ("commode", "lavatory", "wc", "toilet bowl"),
    "bathtub": ("bath tub", "tub", "bath"),
    "shower": ("shower stall", "shower cubicle", "shower head", "showerhead", "shower enclosure"),
    "towel": ("bath towel", "hand towel", "towel rack", "towel rail", "towel bar", "towel ring"),
    "toilet paper": ("toilet roll", "toilet paper holder", "tissue roll"),
    "soap dispenser": ("soap", "soap dish", "soap bottle"),
    "toothbrush": ("toothbrush holder",),
    "hair dryer": ("hairdryer", "blow dryer"),
    "scale": ("bathroom scale", "weighing scale"),
    # doors, windows, structure that is an object instance
    "door": ("doorway", "front door", "sliding door", "french door", "glass door", "door frame"),
    "window": ("windowpane", "window pane", "window sill", "windowsill", "skylight", "bay window", "window frame"),
    "stairs": ("staircase", "stairway", "stair", "flight of stairs", "stairwell", "banister", "railing",
               "handrail"),
    "column": ("pillar",),
    "light switch": ("switch", "wall switch", "power outlet", "outlet", "socket", "electrical outlet"),
    "thermostat": (),
    "vent": ("air vent", "ventilation grille"),
    # misc objects
    "book": ("books", "novel", "magazine", "notebook", "binder", "folder"),
    "trash can": ("garbage can", "trash bin", "waste bin", "wastebasket", "waste basket", "dustbin",
                  "rubbish bin", "garbage bin", "recycling bin", "bin can", "wastebin"),
    "bag": ("backpack", "handbag", "purse", "suitcase", "luggage", "duffel bag", "tote bag"),
    "umbrella": (),
    "shoe": ("shoes", "sneaker", "boot", "slipper", "sandal"),
    "clothes": ("clothing", "shirt", "jacket", "coat", "dress", "sweater", "garment", "towel robe", "robe"),
    "hat": ("cap",),
    "toy": ("teddy bear", "stuffed animal", "doll", "plush toy", "toy car", "lego"),
    "ball": ("basketball", "football", "soccer ball", "tennis ball", "exercise ball"),
    "guitar": ("acoustic guitar", "electric guitar", "bass guitar"),
    "piano": ("upright piano", "grand piano", "keyboard piano", "digital piano"),
    "drum": ("drum kit", "drum set", "drums"),
    "bicycle": ("bike", "exercise bike", "stationary bike"),
    "treadmill": ("running machine",),
    "exercise equipment": ("dumbbell", "weights", "weight bench", "yoga mat", "rowing machine",
                           "elliptical"),
    "fish tank": ("aquarium",),
    "pet bed": ("dog bed", "cat bed", "cat tree", "scratching post"),
    "tissue box": ("tissues", "kleenex"),
    "paper": ("papers", "file", "document", "documents", "newspaper", "letter"),
    "pen holder": ("pencil cup", "pencil holder"),
    "easel": (),
    "sewing machine": (),
    "fire extinguisher": ("extinguisher",),
    "smoke detector": ("smoke alarm",),
    "ladder": ("step ladder", "stepladder"),
    "broom": ("mop", "dustpan"),
    "bucket": ("pail",),
    "cart": ("trolley", "serving cart", "bar cart", "kitchen cart"),
    "room divider": ("folding screen", "partition", "divider"),
    "pool table": ("billiard table", "snooker table"),
    "ping pong table": ("table tennis table",),
    "foosball table": ("foosball",),
    "changing table": ("changing station",),
    "bar": ("wet bar", "home bar", "minibar", "mini bar"),
    "wine rack": ("wine cabinet", "wine cooler"),
    "water dispenser": ("water cooler",),
    "projector": ("projector screen",),
    "camera": ("security camera", "webcam"),
    "tablet": ("ipad",),
    "cell phone": ("mobile phone", "smartphone", "cellphone"),
    "headphones": ("headset", "earphones"),
    "game board": ("chessboard", "chess board", "board game"),
    "jewelry box": ("jewellery box",),
    "sculpture stand": ("pedestal", "plinth"),
    "mailbox": ("letter box",),
    "key holder": ("key rack",),
    "plant stand": ("music stand", "display stand"),
    "workbench": ("work bench", "tool bench"),
    "tool box": ("toolbox",),
    "doll house": ("dollhouse",),
    "bookend": ("book end",),
    "photo album": (),
    "kitchen utensil": ("utensil", "spatula", "ladle", "whisk", "utensil holder"),
    "spice rack": ("spice shelf",),
    "cooler": ("ice box",),
    "storage rack": ("metal rack", "wire rack"),
}

# A category that is a kind of another ("armchair" is a chair): used only to find the target's mention
# when the caption names a more specific kind than the given target category.
PARENTS: dict[str, str] = {
    "armchair": "chair", "office chair": "chair", "dining chair": "chair", "stool": "chair",
    "coffee table": "table", "dining table": "table", "nightstand": "table", "desk": "table",
    "tv stand": "cabinet", "dresser": "cabinet", "wardrobe": "cabinet", "vanity": "table",
    "bookshelf": "shelf", "chandelier": "light", "lamp": "light", "monitor": "tv",
    "pool table": "table", "ping pong table": "table", "foosball table": "table", "changing table": "table",
    "ottoman": "stool", "bean bag": "chair", "kitchen cabinet": "cabinet",
}

COLORS: frozenset[str] = frozenset(_words("""
red orange yellow green blue purple violet pink brown black white gray grey beige tan cream ivory
navy teal turquoise maroon burgundy gold golden silver magenta cyan lavender olive khaki charcoal
crimson scarlet mustard peach coral mint aqua indigo taupe bronze copper lilac mauve rust salmon
amber emerald fuchsia plum ochre sepia ebony chartreuse periwinkle cerulean azure vermilion
off-white multicolored multicolor multi-colored multi-color colorful colourful rainbow
reddish orangish orangey yellowish greenish bluish blueish purplish pinkish brownish blackish
whitish grayish greyish beigeish
"""))

# Words that qualify a colour ("dark brown", "pale blue", "navy blue", "hot pink").
COLOR_MODIFIERS: frozenset[str] = frozenset(_words("""
dark light pale bright deep pastel royal baby sky hot forest dusty muted soft vivid neon dull rich
warm cool matte glossy metallic jet pure snow off medium faded vibrant powder lime sea midnight
"""))

# Nouns after a colour that describe a pattern of the object rather than another object
# ("blue with white accents", "red and white stripes").
PATTERN_NOUNS: frozenset[str] = frozenset(_words("""
accent trim stripe strip pattern detail detailing highlight dot spot polka border edging print
tone hue finish color colour paint marking
"""))

SHAPES: frozenset[str] = frozenset(_words("""
round square rectangular oval circular triangular curved cylindrical hexagonal octagonal spherical
cubic oblong arched semicircular conical pentagonal elliptical rounded angular boxy rectangle circle
"""))
# "l-shaped", "u-shaped", "heart-shaped": any "-shaped" word is a shape too (see is_shape_word).

MATERIALS: frozenset[str] = frozenset(_words("""
wooden wood oak pine walnut maple mahogany teak cherry birch bamboo rattan wicker metal metallic
steel iron aluminum aluminium chrome brass glass marble granite stone concrete ceramic porcelain
leather suede fabric cloth cotton linen velvet wool woolen plastic acrylic vinyl cane plywood
upholstered tufted stainless wrought lacquered tiled brick
"""))

# Head nouns that are never context objects: directions, regions, parts, rooms as places,
# surfaces of the room itself (walls, floor and ceiling are everywhere, so they disambiguate nothing
# and the instance map does not hold them), people and abstract words.
NON_OBJECTS: frozenset[str] = frozenset(_words("""
left right front back behind top bottom side middle center centre corner edge end area region part
portion half space spot place position direction view image scene shot foreground
background distance way target goal near far room bedroom bathroom kitchen livingroom hallway hall corridor
lobby office study den attic basement garage closetspace entrance entryway foyer balcony porch patio
laundry pantry nursery playroom library gym house home apartment building floor ceiling wall
wallpaper tile thing stuff item object one something anything color colour shape style design
material texture size pattern piece set pair couple lot bunch number row group person man woman
people child kid boy girl someone light's daylight sunlight shadow glow reflection surface level
upstairs downstairs inside outside interior exterior
"""))

# Regions of an object that another object can be on or at ("on the top", "on its surface"): with no
# "of X" after them they refer to the object the sentence is about. All are also NON_OBJECTS.
OBJECT_REGIONS: frozenset[str] = frozenset(_words("""
top surface side edge end corner front back bottom middle center centre
"""))

# Multi-word places that contain object words ("living room", "dining room") and must not match.
NON_OBJECT_PHRASES: tuple[str, ...] = (
    "living room", "dining room", "family room", "sitting room", "guest room", "laundry room",
    "utility room", "rest room", "restroom", "powder room", "dressing room", "game room", "tv room",
    "bath room", "bed room", "kitchen area", "dining area", "seating area", "living area",
    "work area", "home office", "walk-in closet", "walk in closet",
)

# "the image" words that make a position phrase frame-relative ("on the left side of the image").
# "picture" is left out on purpose: it is an object category here (a painting), so "to the left of the
# picture" is a relation to that object, not a position in the image.
FRAME_WORDS: frozenset[str] = frozenset({"image", "photo", "photograph", "frame", "view", "scene", "shot",
                                         "camera", "screen", "viewpoint"})


def _norm(phrase: str) -> str:
    return " ".join(phrase.lower().replace("_", " ").split())


@lru_cache(maxsize=1)
def surface_to_canonical() -> dict[str, str]:
    """Every surface form (singular, lower case) -> its canonical label."""
    table: dict[str, str] = {}
    for canon, syns in CATEGORIES.items():
        for s in (canon, *syns):
            table.setdefault(_norm(s), canon)
    return table


def canonical_labels() -> list[str]:
    """The canonical labels (the category vocabulary), sorted."""
    return sorted(set(surface_to_canonical().values()))


def canonical_of(phrase: str) -> str | None:
    """Canonical label of a surface form (already lemmatised/singular), or None if unknown."""
    return surface_to_canonical().get(_norm(phrase))


def is_ancestor(general: str, specific: str) -> bool:
    """True if category ``specific`` is a kind of ``general`` (following PARENTS links)."""
    seen: set[str] = set()
    node = specific
    while node in PARENTS and node not in seen:
        seen.add(node)
        node = PARENTS[node]
        if node == general:
            return True
    return False


def is_color_word(word: str) -> bool:
    w = word.lower()
    if w in COLORS:
        return True
    # "blue-green", "grey-blue", "navy-blue", "off-white"
    parts = w.split("-")
    return len(parts) > 1 and all(p in COLORS or p in COLOR_MODIFIERS for p in parts) and parts[-1] in COLORS


def is_shape_word(word: str) -> bool:
    w = word.lower()
    return w in SHAPES or (w.endswith("-shaped") and len(w) > len("-shaped"))
