//! The semantic classes of the bucketed, speed-normalised EPE (the Argoverse 2 scene-flow
//! challenge's metric since 2024: background, car, other vehicles, pedestrians, wheeled
//! vulnerable road users), and how VoD's annotated classes map onto them.

use cmflow_vod::ObjectClass;

/// A point's class for the bucketed EPE, stored per point as `gt_class` (its `u8` value).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
#[repr(u8)]
pub enum FlowClass {
    /// Outside every annotated box, or in a box of a class that does not move by itself.
    Background = 0,
    Car = 1,
    /// Trucks and other vehicles.
    OtherVehicle = 2,
    Pedestrian = 3,
    /// Cyclists, riders, bicycles, mopeds, scooters, motorbikes and other ridden things.
    WheeledVru = 4,
}

impl FlowClass {
    pub const ALL: [FlowClass; 5] = [
        Self::Background,
        Self::Car,
        Self::OtherVehicle,
        Self::Pedestrian,
        Self::WheeledVru,
    ];

    /// The class of a point inside a box of `class`. Static things (bicycle racks, human
    /// depictions such as statues), `DontCare` regions and class names cmflow does not know are
    /// background: the metric asks how well things that move by themselves are followed.
    pub fn of(class: &ObjectClass) -> Self {
        match class {
            ObjectClass::Car => Self::Car,
            ObjectClass::Truck | ObjectClass::VehicleOther => Self::OtherVehicle,
            ObjectClass::Pedestrian => Self::Pedestrian,
            ObjectClass::Cyclist
            | ObjectClass::Rider
            | ObjectClass::Bicycle
            | ObjectClass::MopedScooter
            | ObjectClass::Motor
            | ObjectClass::RideOther
            | ObjectClass::RideUncertain => Self::WheeledVru,
            ObjectClass::BicycleRack | ObjectClass::HumanDepiction | ObjectClass::DontCare | ObjectClass::Other(_) => {
                Self::Background
            }
        }
    }

    /// The stored value back as a class (`None` for a value no class has).
    pub fn from_u8(v: u8) -> Option<Self> {
        Self::ALL.get(usize::from(v)).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Background => "background",
            Self::Car => "car",
            Self::OtherVehicle => "other vehicle",
            Self::Pedestrian => "pedestrian",
            Self::WheeledVru => "wheeled VRU",
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_class_round_trips_and_vod_classes_map() {
        for c in FlowClass::ALL {
            assert_eq!(FlowClass::from_u8(c as u8), Some(c));
        }
        assert_eq!(FlowClass::from_u8(5), None);
        assert_eq!(FlowClass::of(&ObjectClass::Cyclist), FlowClass::WheeledVru);
        assert_eq!(FlowClass::of(&ObjectClass::Truck), FlowClass::OtherVehicle);
        assert_eq!(FlowClass::of(&ObjectClass::BicycleRack), FlowClass::Background);
        assert_eq!(
            FlowClass::of(&ObjectClass::Other("hoverboard".into())),
            FlowClass::Background
        );
    }
}
