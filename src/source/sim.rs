//! The simulated source: the rig's devices rendered from a scene, with
//! ground truth to score against. A real mirror (or its emulator) or real
//! cameras can stand in for the simulated ones; the simulated devices then
//! render what the real ones point them at.

use super::rig::{RigDevices, RigPlugin};
use crate::sim::{SceneRenderer, SimFaults, SimMirror, SimSearchCamera, SimWideCamera};
use crate::timing::HostTimes;
use bevy_app::{App, Plugin};
use saccade_components::rig::RigDescription;
use saccade_components::{Mirror, SearchCamera, WideCamera};
use std::sync::{Arc, Mutex};

/// The simulated source: the rig's devices rendered from a scene. A real
/// mirror (or its emulator) can stand in for the simulated one; the
/// cameras then render what that mirror's moves point them at.
pub struct SimSourcePlugin {
    pub renderer: Arc<SceneRenderer>,
    pub faults: SimFaults,
    pub seed: u64,
    pub times: Arc<HostTimes>,
    /// Taken once, when the plugin is built.
    pub mirror: Mutex<Option<Box<dyn Mirror>>>,
    pub search_camera: Mutex<Option<Box<dyn SearchCamera>>>,
    pub wide_camera: Mutex<Option<Box<dyn WideCamera>>>,
}

impl Plugin for SimSourcePlugin {
    fn build(&self, app: &mut App) {
        let real = take(&self.mirror);
        let search = take(&self.search_camera);
        let wide = take(&self.wide_camera);
        let rig = describe_rig(
            &self.renderer,
            real.as_deref(),
            search.as_deref(),
            wide.as_deref(),
        );
        let camera: Box<dyn SearchCamera> = match search {
            Some(c) => c,
            None => Box::new(SimSearchCamera::new(
                self.renderer.clone(),
                rig.search_timing,
                &self.faults,
                self.seed,
            )),
        };
        let wide: Box<dyn WideCamera> = match wide {
            Some(c) => c,
            None => Box::new(SimWideCamera::new(self.renderer.clone(), rig.wide_timing)),
        };
        let mirror: Box<dyn Mirror> = match real {
            Some(m) => m,
            None => Box::new(SimMirror::new(rig.mirror.clone(), &self.faults, self.seed)),
        };
        app.add_plugins(RigPlugin {
            devices: Mutex::new(Some(RigDevices {
                mirror,
                camera,
                wide,
            })),
            description: rig,
            truth: Some(Arc::new(self.renderer.scene.clone())),
            times: self.times.clone(),
        });
    }
}

/// The rig as recorded and planned with: the simulated rig's, with the
/// figures of any real device in its place (a controller's ramp and
/// limits as its HELLO reported them, a camera's frame rate and exposure
/// as it accepted them).
pub fn describe_rig(
    renderer: &SceneRenderer,
    mirror: Option<&dyn Mirror>,
    search: Option<&dyn SearchCamera>,
    wide: Option<&dyn WideCamera>,
) -> RigDescription {
    let mut rig = renderer.rig_description();
    if let Some(m) = mirror {
        rig.mirror = m.model().clone();
    }
    if let Some(c) = search {
        rig.search_timing = c.timing();
    }
    if let Some(c) = wide {
        rig.wide_timing = c.timing();
    }
    rig
}

/// What a source plugin's device slot holds, taken out once.
fn take<T: ?Sized>(slot: &Mutex<Option<Box<T>>>) -> Option<Box<T>> {
    slot.lock().ok().and_then(|mut s| s.take())
}
