"""Aircraft types of the simulated sky, with their real dimensions and performance.

The paper's efficiency depends on aircraft size (section "Performance Evaluations Using
ADS-B-Equipped Aircraft": length as a proxy for size; apparent size = max of projected length
and wingspan), so every simulated flight carries a real type. ``size_m`` is max(length,
wingspan), the extent the renderer projects.

Sources of the figures: the manufacturers' published specifications (Cessna 172S / 182T and
Citation Excel, Piper Archer, Cirrus SR22, Diamond DA40 NG and Beechcraft G36 specification
sheets and POHs; Embraer, Bombardier and De Havilland Canada product specifications; Airbus
"Aircraft Characteristics - Airport and Maintenance Planning" documents; Boeing "Airplane
Characteristics for Airport Planning" documents; Robinson, Airbus Helicopters and Sikorsky
technical data). Lengths and spans are overall (helicopters: length with rotors turning, "span"
= main rotor diameter); A319/A320/A321 ceo are the wingtip-fence versions, A20N/A21N carry
sharklets, 737s blended winglets, E75L the long (enhanced) wing, B763 no winglets. Speeds are
typical cruise true airspeeds, climb rates typical initial climb rates and approach speeds
typical final-approach speeds, rounded; they drive the simulator's kinematics, not performance
analysis.

The ``category`` set is fixed by the renderer's contract ({"light", "regional", "airliner",
"widebody", "rotorcraft"}); it has no business-jet class, so business jets count as
``"regional"`` (twin jets between light aircraft and airliners in size and speed).
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["AIRCRAFT_TYPES", "CATEGORIES", "KT", "AircraftType", "aircraft_type", "types_in"]

KT = 0.514444  # m/s per knot
FPM = 0.00508  # m/s per foot per minute

CATEGORIES = ("light", "regional", "airliner", "widebody", "rotorcraft")

# ADS-B emitter categories as OpenSky's aircraft database spells them.
_LIGHT = "Light (< 15500 lbs)"
_SMALL = "Small (15500 to 75000 lbs)"
_LARGE = "Large (75000 to 300000 lbs)"
_HEAVY = "Heavy (> 300000 lbs)"
_ROTOR = "Rotorcraft"


@dataclass(frozen=True)
class AircraftType:
    """One ICAO type designator: identity, real dimensions (m) and typical performance (m/s)."""

    typecode: str
    manufacturer: str
    model: str
    length_m: float
    wingspan_m: float
    category: str
    cruise_speed_mps: float
    climb_rate_mps: float
    approach_speed_mps: float
    manufacturer_icao: str = ""
    icao_class: str = ""  # ICAO aircraft description: L1P, L2J, L2T, H1P, H2T
    engines: str = ""
    emitter_category: str = ""

    def __post_init__(self) -> None:
        if self.category not in CATEGORIES:
            raise ValueError(f"{self.typecode}: category {self.category!r} not in {CATEGORIES}")
        if min(self.length_m, self.wingspan_m, self.cruise_speed_mps, self.climb_rate_mps) <= 0:
            raise ValueError(f"{self.typecode}: dimensions and speeds must be positive")

    @property
    def size_m(self) -> float:
        """The object's largest extent, max(length, wingspan): what the camera can resolve."""
        return max(self.length_m, self.wingspan_m)


def _t(code, mfr, mfr_icao, model, length, span, cat, cruise_kt, climb_fpm, app_kt, cls, eng,
       emitter) -> AircraftType:
    return AircraftType(
        typecode=code,
        manufacturer=mfr,
        model=model,
        length_m=length,
        wingspan_m=span,
        category=cat,
        cruise_speed_mps=round(cruise_kt * KT, 2),
        climb_rate_mps=round(climb_fpm * FPM, 2),
        approach_speed_mps=round(app_kt * KT, 2),
        manufacturer_icao=mfr_icao,
        icao_class=cls,
        engines=eng,
        emitter_category=emitter,
    )


_TYPES = [
    # code, manufacturer, ICAO manufacturer, model, length m, span m, category,
    # cruise kt, climb ft/min, approach kt, ICAO class, engines, ADS-B emitter category
    _t("C172", "Cessna", "CESSNA", "172S Skyhawk SP", 8.28, 11.00, "light",
       124, 730, 65, "L1P", "Lycoming IO-360-L2A", _LIGHT),
    _t("PA28", "Piper", "PIPER", "PA-28-181 Archer III", 7.25, 10.67, "light",
       128, 667, 66, "L1P", "Lycoming O-360-A4M", _LIGHT),
    _t("SR22", "Cirrus Design", "CIRRUS", "SR22", 7.92, 11.68, "light",
       183, 1270, 80, "L1P", "Continental IO-550-N", _LIGHT),
    _t("DA40", "Diamond Aircraft", "DIAMOND", "DA 40 NG", 8.06, 11.63, "light",
       150, 1000, 70, "L1P", "Austro Engine AE300", _LIGHT),
    _t("C182", "Cessna", "CESSNA", "182T Skylane", 8.84, 10.97, "light",
       145, 924, 70, "L1P", "Lycoming IO-540-AB1A5", _LIGHT),
    _t("BE36", "Beechcraft", "BEECH", "G36 Bonanza", 8.38, 10.21, "light",
       176, 1230, 80, "L1P", "Continental IO-550-B", _LIGHT),
    # Business jets (category "regional", see the module docstring).
    _t("C56X", "Cessna", "CESSNA", "560XL Citation Excel", 15.79, 17.17, "regional",
       430, 3500, 110, "L2J", "2 x P&WC PW545A", _SMALL),
    _t("E55P", "Embraer", "EMBRAER", "EMB-505 Phenom 300", 15.64, 16.21, "regional",
       450, 4000, 110, "L2J", "2 x P&WC PW535E", _SMALL),
    _t("CL35", "Bombardier", "BOMBARDIER", "BD-100-1A10 Challenger 350", 20.92, 21.00,
       "regional", 470, 4000, 115, "L2J", "2 x Honeywell HTF7350", _SMALL),
    # Regional airliners.
    _t("E145", "Embraer", "EMBRAER", "ERJ 145LR", 29.87, 20.04, "regional",
       450, 2500, 135, "L2J", "2 x Rolls-Royce AE3007A1", _SMALL),
    _t("E170", "Embraer", "EMBRAER", "ERJ 170-100 LR", 29.90, 26.00, "regional",
       450, 2500, 125, "L2J", "2 x GE CF34-8E5", _LARGE),
    _t("E75L", "Embraer", "EMBRAER", "ERJ 170-200 LR (E175)", 31.68, 28.65, "regional",
       450, 2500, 125, "L2J", "2 x GE CF34-8E5", _LARGE),
    _t("CRJ9", "Bombardier", "BOMBARDIER", "CL-600-2D24 (CRJ900)", 36.20, 24.85, "regional",
       450, 2500, 135, "L2J", "2 x GE CF34-8C5", _LARGE),
    _t("DH8D", "De Havilland Canada", "DE HAVILLAND CANADA", "DHC-8-402 (Dash 8-400)",
       32.81, 28.42, "regional", 360, 2000, 120, "L2T", "2 x P&WC PW150A", _SMALL),
    # Narrow-body airliners.
    _t("A319", "Airbus", "AIRBUS", "A319-112", 33.84, 34.10, "airliner",
       450, 2500, 130, "L2J", "2 x CFM56-5B6/3", _LARGE),
    _t("A320", "Airbus", "AIRBUS", "A320-232", 37.57, 34.10, "airliner",
       450, 2500, 135, "L2J", "2 x IAE V2527-A5", _LARGE),
    _t("A321", "Airbus", "AIRBUS", "A321-231", 44.51, 34.10, "airliner",
       450, 2300, 140, "L2J", "2 x IAE V2533-A5", _LARGE),
    _t("A20N", "Airbus", "AIRBUS", "A320-271N", 37.57, 35.80, "airliner",
       450, 2500, 135, "L2J", "2 x P&W PW1127G-JM", _LARGE),
    _t("A21N", "Airbus", "AIRBUS", "A321-271NX", 44.51, 35.80, "airliner",
       450, 2300, 140, "L2J", "2 x P&W PW1133G-JM", _LARGE),
    _t("B737", "Boeing", "BOEING", "737-7H4", 33.63, 35.79, "airliner",
       450, 2500, 130, "L2J", "2 x CFM56-7B24", _LARGE),
    _t("B738", "Boeing", "BOEING", "737-823", 39.47, 35.79, "airliner",
       453, 2500, 145, "L2J", "2 x CFM56-7B26", _LARGE),
    _t("B39M", "Boeing", "BOEING", "737-9", 42.16, 35.92, "airliner",
       453, 2500, 145, "L2J", "2 x CFM LEAP-1B28", _LARGE),
    # Wide-body airliners.
    _t("B763", "Boeing", "BOEING", "767-332ER", 54.94, 47.57, "widebody",
       459, 2000, 140, "L2J", "2 x P&W PW4060", _HEAVY),
    _t("B772", "Boeing", "BOEING", "777-224ER", 63.73, 60.93, "widebody",
       482, 2000, 140, "L2J", "2 x GE90-94B", _HEAVY),
    _t("B77W", "Boeing", "BOEING", "777-31HER", 73.86, 64.80, "widebody",
       482, 2000, 149, "L2J", "2 x GE90-115B", _HEAVY),
    _t("B789", "Boeing", "BOEING", "787-9", 62.81, 60.12, "widebody",
       488, 2200, 145, "L2J", "2 x GEnx-1B74/75", _HEAVY),
    _t("A333", "Airbus", "AIRBUS", "A330-343", 63.66, 60.30, "widebody",
       470, 2000, 137, "L2J", "2 x Rolls-Royce Trent 772B", _HEAVY),
    _t("A359", "Airbus", "AIRBUS", "A350-941", 66.80, 64.75, "widebody",
       488, 2200, 140, "L2J", "2 x Rolls-Royce Trent XWB-84", _HEAVY),
    # Rotorcraft.
    _t("R44", "Robinson Helicopter", "ROBINSON", "R44 Raven II", 11.66, 10.06, "rotorcraft",
       110, 1000, 60, "H1P", "Lycoming IO-540-AE1A5", _ROTOR),
    _t("EC35", "Airbus Helicopters", "EUROCOPTER", "EC135 P2+", 12.16, 10.20, "rotorcraft",
       125, 1500, 60, "H2T", "2 x P&WC PW206B2", _ROTOR),
    _t("S76", "Sikorsky", "SIKORSKY", "S-76C++", 16.00, 13.41, "rotorcraft",
       145, 1650, 70, "H2T", "2 x Safran Arriel 2S2", _ROTOR),
]

AIRCRAFT_TYPES: dict[str, AircraftType] = {t.typecode: t for t in _TYPES}


def aircraft_type(typecode: str) -> AircraftType:
    """The type of an ICAO designator, with a clear error for one the simulator does not know."""
    try:
        return AIRCRAFT_TYPES[typecode]
    except KeyError:
        known = sorted(AIRCRAFT_TYPES)
        raise KeyError(f"unknown aircraft type {typecode!r}; known: {known}") from None


def types_in(category: str) -> list[str]:
    """Type designators of one category, in table order."""
    return [t.typecode for t in _TYPES if t.category == category]
