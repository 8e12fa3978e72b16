<?xml version="1.0" encoding="utf-8"?>
<!-- An orthographic view (its extent a scale before the lookat, as Mitsuba's documentation shows)
     of spheres under a directional sun, one of them placed by a matrix. -->
<scene version="3.0.0">
    <integrator type="path">
        <integer name="max_depth" value="2"/>
    </integrator>

    <sensor type="orthographic">
        <float name="near_clip" value="0.5"/>
        <transform name="to_world">
            <scale x="3" y="3"/>
            <lookat origin="0, 4, 8" target="0, 0.5, 0" up="0, 1, 0"/>
        </transform>
        <sampler type="stratified">
            <integer name="sample_count" value="1"/>
            <boolean name="jitter" value="false"/>
        </sampler>
        <film type="hdrfilm">
            <integer name="width" value="64"/>
            <integer name="height" value="48"/>
            <rfilter type="box"/>
        </film>
    </sensor>

    <bsdf type="twosided" id="sand">
        <bsdf type="diffuse">
            <rgb name="reflectance" value="0.75, 0.65, 0.5"/>
        </bsdf>
    </bsdf>

    <shape type="sphere">
        <point name="center" x="0" y="-100" z="0"/>
        <float name="radius" value="100"/>
        <ref id="sand"/>
    </shape>
    <shape type="sphere">
        <transform name="to_world">
            <matrix value="0.8 0 0 -1.5  0 0.8 0 0.8  0 0 0.8 0  0 0 0 1"/>
        </transform>
        <bsdf type="twosided">
            <bsdf type="diffuse">
                <rgb name="reflectance" value="0.7, 0.3, 0.2"/>
            </bsdf>
        </bsdf>
    </shape>
    <shape type="sphere">
        <point name="center" x="1.3" y="0.7" z="1"/>
        <float name="radius" value="0.7"/>
        <ref id="sand"/>
    </shape>

    <emitter type="directional">
        <vector name="direction" x="-0.5" y="-1" z="-0.35"/>
        <rgb name="irradiance" value="2.6, 2.5, 2.3"/>
    </emitter>
</scene>
